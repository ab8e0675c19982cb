#include "readers/rosbag/ros_bag.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <optional>

namespace mapserver::readers {
namespace {

// sensor_msgs/PointField datatypes.
enum : uint8_t { kInt8 = 1, kUint8 = 2, kInt16 = 3, kUint16 = 4, kInt32 = 5, kUint32 = 6, kFloat32 = 7, kFloat64 = 8 };

int SizeOf(uint8_t datatype) {
  switch (datatype) {
    case kInt8:
    case kUint8:
      return 1;
    case kInt16:
    case kUint16:
      return 2;
    case kInt32:
    case kUint32:
    case kFloat32:
      return 4;
    case kFloat64:
      return 8;
    default:
      return 0;
  }
}

template <typename T>
T Load(const uint8_t* p) {
  T value;
  std::memcpy(&value, p, sizeof(T));
  return value;
}

double ValueAt(const uint8_t* p, uint8_t datatype) {
  switch (datatype) {
    case kInt8:
      return Load<int8_t>(p);
    case kUint8:
      return Load<uint8_t>(p);
    case kInt16:
      return Load<int16_t>(p);
    case kUint16:
      return Load<uint16_t>(p);
    case kInt32:
      return Load<int32_t>(p);
    case kUint32:
      return Load<uint32_t>(p);
    case kFloat32:
      return static_cast<double>(Load<float>(p));
    default:
      return Load<double>(p);
  }
}

// The field named one of `names`, checked against the point step; nullopt when absent.
StatusOr<std::optional<rosbag_io::BagCloudField>> FindField(const rosbag_io::BagCloud& cloud,
                                                            std::initializer_list<const char*> names,
                                                            const std::string& where) {
  for (const rosbag_io::BagCloudField& f : cloud.fields) {
    for (const char* name : names) {
      if (f.name != name) continue;
      const int size = SizeOf(f.datatype);
      if (size == 0) {
        return InvalidArgumentError(where + ": field " + f.name + " has unknown datatype " +
                                    std::to_string(f.datatype));
      }
      if (f.count != 1) {
        return InvalidArgumentError(where + ": field " + f.name + " has count " + std::to_string(f.count) +
                                    ", expected 1");
      }
      if (static_cast<uint64_t>(f.offset) + static_cast<uint64_t>(size) > cloud.point_step) {
        return InvalidArgumentError(where + ": field " + f.name + " ends beyond point_step " +
                                    std::to_string(cloud.point_step));
      }
      return std::optional<rosbag_io::BagCloudField>(f);
    }
  }
  return std::optional<rosbag_io::BagCloudField>();
}

}  // namespace

StatusOr<Scan> ScanFromCloud(const rosbag_io::BagCloud& cloud, const std::string& where) {
  if (cloud.is_bigendian) return InvalidArgumentError(where + ": big-endian clouds are not read");
  const uint64_t expected = static_cast<uint64_t>(cloud.height) * cloud.row_step;
  if (cloud.point_step == 0 || static_cast<uint64_t>(cloud.width) * cloud.point_step > cloud.row_step ||
      expected != cloud.data.size()) {
    return DataLossError(where + ": " + std::to_string(cloud.data.size()) + " data bytes for height " +
                         std::to_string(cloud.height) + ", width " + std::to_string(cloud.width) + ", point_step " +
                         std::to_string(cloud.point_step) + ", row_step " + std::to_string(cloud.row_step));
  }
  std::optional<rosbag_io::BagCloudField> xyz[3];
  const char* axis_names[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    StatusOr<std::optional<rosbag_io::BagCloudField>> field = FindField(cloud, {axis_names[a]}, where);
    if (!field.ok()) return field.status();
    if (!*field || ((*field)->datatype != kFloat32 && (*field)->datatype != kFloat64)) {
      return InvalidArgumentError(where + ": expected a FLOAT32 or FLOAT64 field " + axis_names[a]);
    }
    xyz[a] = **field;
  }
  StatusOr<std::optional<rosbag_io::BagCloudField>> intensity =
      FindField(cloud, {"intensity", "i", "reflectivity"}, where);
  if (!intensity.ok()) return intensity.status();
  StatusOr<std::optional<rosbag_io::BagCloudField>> ring = FindField(cloud, {"ring"}, where);
  if (!ring.ok()) return ring.status();
  if (*ring && ((*ring)->datatype == kFloat32 || (*ring)->datatype == kFloat64)) {
    return InvalidArgumentError(where + ": field ring must be an integer type");
  }

  Scan scan;
  scan.timestamp_s = cloud.stamp_s;
  scan.sensor_id = cloud.frame;
  // A cloud without columns has no points, however many rows it says (a row_step of 0 lets any
  // height match empty data; found by tests/fuzz/ros2_bag_fuzzer).
  if (cloud.width == 0) return scan;
  scan.points_sensor.reserve(static_cast<size_t>(cloud.height) * cloud.width);
  for (uint32_t row = 0; row < cloud.height; ++row) {
    const uint8_t* row_start = cloud.data.data() + static_cast<size_t>(row) * cloud.row_step;
    for (uint32_t col = 0; col < cloud.width; ++col) {
      const uint8_t* p = row_start + static_cast<size_t>(col) * cloud.point_step;
      double v[3];
      for (int a = 0; a < 3; ++a) v[a] = ValueAt(p + xyz[a]->offset, xyz[a]->datatype);
      PointXYZI point;
      point.x = static_cast<float>(v[0]);
      point.y = static_cast<float>(v[1]);
      point.z = static_cast<float>(v[2]);
      // NaN returns, and FLOAT64 values beyond float range (found by ros2_bag_fuzzer), are left out.
      if (!std::isfinite(point.x) || !std::isfinite(point.y) || !std::isfinite(point.z)) continue;
      if (*intensity) point.intensity = static_cast<float>(ValueAt(p + (*intensity)->offset, (*intensity)->datatype));
      scan.points_sensor.push_back(point);
      if (*ring) {
        const double r = ValueAt(p + (*ring)->offset, (*ring)->datatype);
        if (r < 0 || r > std::numeric_limits<uint16_t>::max()) {
          return InvalidArgumentError(where + ": ring " + std::to_string(r) + " out of range 0..65535");
        }
        scan.ring.push_back(static_cast<uint16_t>(r));
      }
    }
  }
  return scan;
}

StatusOr<Transform3d> TransformOf(const rosbag_io::BagTransform& transform, const std::string& where) {
  const auto& t = transform.translation;
  const auto& q = transform.rotation_xyzw;
  for (double v : {t[0], t[1], t[2], q[0], q[1], q[2], q[3]}) {
    if (!std::isfinite(v)) return InvalidArgumentError(where + ": a non-finite transform value");
  }
  Eigen::Quaterniond rotation(q[3], q[0], q[1], q[2]);
  if (rotation.norm() < 0.5) {
    return InvalidArgumentError(where + ": quaternion of norm " + std::to_string(rotation.norm()) +
                                " (expected a unit quaternion)");
  }
  rotation.normalize();
  Transform3d T = Transform3d::Identity();
  T.linear() = rotation.toRotationMatrix();
  T.translation() = Eigen::Vector3d(t[0], t[1], t[2]);
  return T;
}

}  // namespace mapserver::readers

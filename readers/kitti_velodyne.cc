#include "readers/kitti_velodyne.h"

#include "readers/file_util.h"

namespace mapserver::readers {

StatusOr<Scan> ParseKittiVelodyneBin(std::string_view data, const std::string& name) {
  return GuardExceptions<StatusOr<Scan>>(name, [&]() -> StatusOr<Scan> {
    const size_t num_points = data.size() / kKittiVelodyneRecordBytes;
    if (data.size() % kKittiVelodyneRecordBytes != 0) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, num_points * kKittiVelodyneRecordBytes,
                           "partial point record (file size " + std::to_string(data.size()) +
                               " is not a multiple of 16)");
    }
    Scan scan;
    scan.sensor_id = "velodyne";
    scan.points_sensor.resize(num_points);
    for (size_t i = 0; i < num_points; ++i) {
      const char* p = data.data() + i * kKittiVelodyneRecordBytes;
      PointXYZI& point = scan.points_sensor[i];
      point.x = LoadLittleEndian<float>(p);
      point.y = LoadLittleEndian<float>(p + 4);
      point.z = LoadLittleEndian<float>(p + 8);
      point.intensity = LoadLittleEndian<float>(p + 12);
    }
    return scan;
  });
}

StatusOr<Scan> ReadKittiVelodyneBin(const std::string& path) {
  StatusOr<std::string> data = ReadFileToString(path);
  if (!data.ok()) return data.status();
  return ParseKittiVelodyneBin(*data, path);
}

Status WriteKittiVelodyneBin(const std::string& path, const Scan& scan) {
  return GuardExceptions<Status>(path, [&]() -> Status {
    std::string out;
    out.reserve(scan.size() * kKittiVelodyneRecordBytes);
    for (const PointXYZI& p : scan.points_sensor) {
      AppendLittleEndian(p.x, &out);
      AppendLittleEndian(p.y, &out);
      AppendLittleEndian(p.z, &out);
      AppendLittleEndian(p.intensity, &out);
    }
    return WriteStringToFile(path, out);
  });
}

}  // namespace mapserver::readers

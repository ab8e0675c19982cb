// The messages of a ROS bag that a replay needs, as plain structs, and the reader interface both
// bag formats implement: ROS 1 bags (ros_bag_io.h, Debian's rosbag_storage) and ROS 2 bags
// (ros2_bag.h, sqlite3 storage with CDR messages).
//
// C++17 on purpose: ros_bag_io.cc includes it with the generated ROS 1 message headers, which do
// not compile as C++20, so errors are strings here; readers/rosbag/ros_bag.h turns them into the
// project's types. Stamps are header stamps (seconds since the epoch), not the bag's record times.
// Message types are named the ROS 1 way ("sensor_msgs/PointCloud2") for both formats.
// Thread-safety: one reader is used from one thread at a time.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace mapserver::readers::rosbag_io {

// The message types read, as BagTopic::type names them.
inline constexpr char kPointCloud2Type[] = "sensor_msgs/PointCloud2";
inline constexpr char kOdometryType[] = "nav_msgs/Odometry";
inline constexpr char kNavSatFixType[] = "sensor_msgs/NavSatFix";
inline constexpr char kImuType[] = "sensor_msgs/Imu";
inline constexpr char kTfMessageType[] = "tf2_msgs/TFMessage";

struct BagTopic {
  std::string name;
  std::string type;  // e.g. "sensor_msgs/PointCloud2"
  uint64_t messages = 0;
};

// geometry_msgs/TransformStamped (tf2_msgs/TFMessage entries) or nav_msgs/Odometry's pose: the
// pose of `child` in `parent`.
struct BagTransform {
  double stamp_s = 0.0;
  std::string parent;
  std::string child;
  std::array<double, 3> translation{};
  std::array<double, 4> rotation_xyzw{0, 0, 0, 1};
};

// sensor_msgs/NavSatFix.
struct BagFix {
  double stamp_s = 0.0;
  std::string frame;
  int status = -1;  // NavSatStatus: -1 no fix, 0 fix, 1 SBAS, 2 GBAS
  double latitude_deg = 0.0, longitude_deg = 0.0, altitude_m = 0.0;
  std::array<double, 9> position_covariance{};  // ENU, m^2, row-major
  int covariance_type = 0;                        // 0 unknown, 1 approximated, 2 diagonal known, 3 known
};

// sensor_msgs/Imu's orientation.
struct BagOrientation {
  double stamp_s = 0.0;
  std::string frame;
  std::array<double, 4> rotation_xyzw{0, 0, 0, 1};
  double orientation_covariance_0 = 0.0;  // -1: the message has no orientation
};

struct BagCloudField {
  std::string name;
  uint32_t offset = 0;
  uint8_t datatype = 0;  // sensor_msgs/PointField: 1 INT8 .. 8 FLOAT64
  uint32_t count = 1;
};

// sensor_msgs/PointCloud2, its bytes as they are.
struct BagCloud {
  double stamp_s = 0.0;
  std::string frame;
  uint32_t height = 0, width = 0, point_step = 0, row_step = 0;
  bool is_bigendian = false;
  std::vector<BagCloudField> fields;
  std::vector<uint8_t> data;
};

class BagReader {
 public:
  virtual ~BagReader() = default;

  // "ROS 1" or "ROS 2", for reports.
  virtual std::string Format() const = 0;

  // Every topic with its message type and count, by name.
  virtual std::vector<BagTopic> Topics() const = 0;

  // All messages of one topic, in record order; false and `*error` set on a message that does
  // not deserialise as the type (or a topic of another type).
  virtual bool ReadTransforms(const std::string& topic, std::vector<BagTransform>* out, std::string* error) = 0;  // TFMessage
  virtual bool ReadOdometry(const std::string& topic, std::vector<BagTransform>* out, std::string* error) = 0;
  virtual bool ReadFixes(const std::string& topic, std::vector<BagFix>* out, std::string* error) = 0;
  virtual bool ReadOrientations(const std::string& topic, std::vector<BagOrientation>* out, std::string* error) = 0;

  // The header stamps of a PointCloud2 topic's messages, in record order: what
  // ReadCloud(topic, i) reads as message i.
  virtual bool ListClouds(const std::string& topic, std::vector<double>* stamps_s, std::string* error) = 0;
  virtual bool ReadCloud(const std::string& topic, size_t index, BagCloud* out, std::string* error) = 0;
};

}  // namespace mapserver::readers::rosbag_io

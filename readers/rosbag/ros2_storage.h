// The storage side of a ROS 2 bag (internal to readers/rosbag): each topic's CDR messages in
// record order, from rosbag2's sqlite3 storage (ros2_bag.cc) or an MCAP file (mcap_storage.cc).
// ros2_bag.cc decodes the messages for both.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "common/status.h"

namespace mapserver::readers {

// A ROS 2 bag's storage (sqlite3 or MCAP): each topic's CDR messages in record order.
class Ros2Storage {
 public:
  struct TopicInfo {
    std::string type;      // ROS 1 style, e.g. "sensor_msgs/PointCloud2"
    std::string encoding;  // "cdr"
    uint64_t messages = 0;
  };
  // Called with each message's bytes (valid during the call); false stops the scan.
  using MessageFn = std::function<bool(std::span<const uint8_t>)>;

  virtual ~Ros2Storage() = default;
  virtual const std::map<std::string, TopicInfo>& topics() const = 0;
  // false and `*error` when the storage fails (a stop by `each` is not a failure).
  virtual bool ForEach(const std::string& topic, const MessageFn& each, std::string* error) = 0;
  virtual bool Read(const std::string& topic, size_t index, std::vector<uint8_t>* bytes, std::string* error) = 0;
};

// "sensor_msgs/msg/PointCloud2" -> "sensor_msgs/PointCloud2"; other names as they are.
inline std::string Ros1TypeName(const std::string& type) {
  const size_t at = type.find("/msg/");
  if (at == std::string::npos) return type;
  return type.substr(0, at) + "/" + type.substr(at + 5);
}

// MCAP files (in this order, as one bag) with ROS 2 CDR messages: chunks uncompressed, zstd or
// lz4; every chunk's CRC checked when it has one. NOT_FOUND for a file that is not MCAP,
// DATA_LOSS for one that ends early or fails its CRC, UNIMPLEMENTED for another compression.
StatusOr<std::unique_ptr<Ros2Storage>> OpenMcapStorage(const std::vector<std::filesystem::path>& files);

// A zstd frame (or several) decompressed into `out`, growing with what it yields; DATA_LOSS when
// it does not decode, ends early or yields more than `max_bytes`.
Status ZstdDecompress(std::span<const uint8_t> frame, std::vector<uint8_t>* out, size_t max_bytes);
// compression_mode MESSAGE: each message of `storage` decompressed before it is read.
std::unique_ptr<Ros2Storage> DecompressingMessages(std::unique_ptr<Ros2Storage> storage);
// compression_mode FILE: `file` (NAME.db3.zstd or NAME.mcap.zstd) decompressed into a new
// temporary folder; the path of NAME.db3 / NAME.mcap there. The caller removes the folder.
StatusOr<std::filesystem::path> DecompressFileToTemp(const std::filesystem::path& file);

}  // namespace mapserver::readers

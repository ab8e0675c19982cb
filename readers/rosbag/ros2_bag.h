// A ROS 2 bag (rosbag2) as a BagReader (bag_reader.h): the bag's folder (metadata.yaml and its
// .db3 or .mcap files, read in the order of their split index) or one .db3 or .mcap file, in
// sqlite3 storage (the default of ROS 2 Humble) or MCAP (the default since Iron; chunks
// uncompressed, zstd or lz4), with CDR messages (cdr.h); rosbag2's own compression_format zstd
// in compression_mode MESSAGE (each message) or FILE (NAME_0.db3.zstd, decompressed into a
// temporary file that is removed once opened) too. Message types are reported the ROS 1 way ("sensor_msgs/msg/PointCloud2"
// becomes "sensor_msgs/PointCloud2"); messages of a topic come in the order of their record time
// stamps. The messages read are those of the ROS 1 reader: sensor_msgs PointCloud2, NavSatFix,
// Imu, nav_msgs Odometry and tf2_msgs TFMessage, whose ROS 2 definitions have the same fields
// (std_msgs/Header without seq, builtin_interfaces/Time as int32 sec + uint32 nanosec).
// No ROS 2 installation is needed (Debian 12 ships none).
// Thread-safety: one reader is used from one thread at a time.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>

#include "common/status.h"
#include "readers/rosbag/bag_reader.h"

namespace mapserver::readers {

// NOT_FOUND for a folder without bag files or a file that is not an SQLite database or MCAP;
// UNIMPLEMENTED for another storage or chunk compression; DATA_LOSS for a database without
// rosbag2's tables or an MCAP file that ends early or fails a chunk's CRC.
StatusOr<std::unique_ptr<rosbag_io::BagReader>> OpenRos2Bag(const std::string& path);

// One CDR-encoded sensor_msgs/PointCloud2 message (what the bag's messages table holds).
// INVALID_ARGUMENT for a foreign CDR representation, DATA_LOSS for a message that ends early.
StatusOr<rosbag_io::BagCloud> DecodeCloudCdr(std::span<const uint8_t> message);

// A folder with a rosbag2 metadata.yaml (rosbag2_bagfile_information), .db3 or .mcap files, or
// a *.db3 file that starts like an SQLite database or a *.mcap file that starts like MCAP.
bool LooksLikeRos2Bag(const std::string& path);

}  // namespace mapserver::readers

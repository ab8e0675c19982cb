// ROS 1 bag messages as the project's types: a sensor_msgs/PointCloud2 as a Scan, a transform
// as a Transform3d. The bag itself is read by ros_bag_io.h (ROS 1) or ros2_bag.h (ROS 2).
//
// PointCloud2 fields read: x, y, z (FLOAT32 or FLOAT64, required), intensity (also `i` or
// `reflectivity`; any numeric type, optional, else 0), ring (any integer type, optional). Points
// with a non-finite coordinate (organised clouds mark missing returns with NaN) are left out.
// Big-endian clouds and fields with COUNT > 1 among those read are INVALID_ARGUMENT; a data size
// that does not match height · row_step is DATA_LOSS.
// Thread-safety: free functions.
#pragma once

#include <string>

#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"
#include "readers/rosbag/bag_reader.h"

namespace mapserver::readers {

// The scan of one cloud; its timestamp is the header stamp. `where` prefixes errors (e.g.
// "/velodyne_points message 12").
StatusOr<Scan> ScanFromCloud(const rosbag_io::BagCloud& cloud, const std::string& where);

// T_parent_child of a transform; the quaternion is normalised. INVALID_ARGUMENT naming `where`
// for a non-finite value or a quaternion of norm < 0.5.
StatusOr<Transform3d> TransformOf(const rosbag_io::BagTransform& transform, const std::string& where);

}  // namespace mapserver::readers

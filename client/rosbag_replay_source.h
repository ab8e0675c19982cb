// A ROS bag as a replay source (replay_source.h): a ROS 1 bag (`mapctl replay FILE.bag`) or a ROS 2
// bag in sqlite3 or MCAP storage (`mapctl replay BAG_FOLDER`, `FILE.db3` or `FILE.mcap`;
// readers/rosbag/ros2_bag.h).
// Both formats are read the same way:
//
// What a bag's frames are made of (topics by flag, or found by type when the bag has one of it):
// - scans: one sensor_msgs/PointCloud2 topic (readers/rosbag/ros_bag.h: x, y, z, optional
//   intensity and ring); a frame's time is the cloud's header stamp, its sensor frame the
//   cloud's frame_id;
// - T_base_sensor: the /tf_static chain from the base frame down to the cloud's frame (identity
//   when the base is the sensor);
// - odometry (T_odom_base): a nav_msgs/Odometry topic (its pose of child_frame_id in frame_id),
//   or else the /tf transforms into the base frame; interpolated at the cloud's stamp (linear
//   translation, slerp) when the nearer message lies within the sync tolerance, held at the
//   first / last message within it; none: identity odometry;
// - GNSS: a sensor_msgs/NavSatFix topic (fixes with status >= 0), the nearest within the sync
//   tolerance; sent as ScanFrame.gnss when its covariance is known (horizontal_stddev_m: the
//   root of the mean of the east and north variances);
// - provided poses in the map's ENU frame (kMapEnu) when the bag has fixes and a sensor_msgs/Imu
//   orientation (the IMU frame in ENU, yaw 0 = east, as REP 103 and KITTI bags have it): the fix
//   is taken as the position of the IMU frame's origin (no lever arm), T_map_sensor =
//   T_map_imu · (the /tf_static chain from the IMU frame to the cloud's). Without them,
//   --poses provided sends the odometry as poses in the bag's own frame (kSourceFrame).
// A cloud without the data its frame needs (odometry; in ENU mode a fix and an orientation)
// within the tolerance is left out and counted in Describe().
#pragma once

#include <memory>
#include <string>

#include "client/replay_source.h"

namespace mapserver::client {

// Errors: NOT_FOUND for a file that is not a readable bag; UNIMPLEMENTED for a ROS 2 bag in
// another storage or chunk compression; DATA_LOSS for a damaged one; a topic that is not in it or a
// missing /tf_static chain; INVALID_ARGUMENT for a topic of the wrong type, several topics of a
// type where one is needed (the message names the flag), a bad tolerance, or kProvided without
// poses; the readers'.
// `path` is read as a ROS 1 bag when LooksLikeRosBag, else as a ROS 2 bag.
StatusOr<std::unique_ptr<ReplaySource>> OpenRosBagSource(const std::string& path, const ReplaySourceOptions& options);

// Whether `path` starts like a ROS 1 bag ("#ROSBAG V2.0").
bool LooksLikeRosBag(const std::string& path);

}  // namespace mapserver::client

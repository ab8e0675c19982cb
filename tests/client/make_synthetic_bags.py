#!/usr/bin/python3
"""Writes the SYNTHETIC ROS 1 bags of rosbag_replay_test.cc into OUTDIR (made-up clouds and poses).

synthetic_odometry.bag: /points (frame lidar; x, y, z FLOAT64, intensity UINT8, ring UINT16; the
  third point of every cloud is NaN) at 100.0 + 0.1 k s for k = 0..6; /odom (nav_msgs/Odometry,
  odom -> base_link, x = 10 (t - 100) m, yaw 0) at 100.03 + 0.1 k s for k = 0..4; /tf_static
  base_link -> lidar at (1, 0, 2) m.
synthetic_two_clouds.bag: /front and /rear PointCloud2 topics.
The same two as ROS 2 bags (client/ros2bag_writer.py): synthetic_odometry_ros2/ and
synthetic_two_clouds_ros2/; synthetic_truncated_ros2/, whose only cloud is cut after 60 bytes;
synthetic_cloud.cdr, the CDR bytes of the first /points cloud; synthetic_odometry_mcap/ (MCAP
storage, zstd chunks), synthetic_odometry_mcap_lz4/ (lz4) and synthetic_odometry_mcap_unchunked/
(no chunks), synthetic_odometry_zstd_message/ and synthetic_odometry_zstd_file/ (sqlite3 with
rosbag2's zstd compression per message and per file), the first bag again.
"""
import os
import struct
import sys

import sqlite3

import rosbag
import rospy
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2, PointField
from tf2_msgs.msg import TFMessage


def cloud(stamp, frame, k):
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    msg.height, msg.width = 1, 4
    msg.fields = [PointField("x", 0, PointField.FLOAT64, 1), PointField("y", 8, PointField.FLOAT64, 1),
                  PointField("z", 16, PointField.FLOAT64, 1), PointField("intensity", 24, PointField.UINT8, 1),
                  PointField("ring", 26, PointField.UINT16, 1)]
    msg.point_step, msg.row_step = 28, 28 * 4
    msg.is_bigendian, msg.is_dense = False, False
    data = b""
    for p in range(4):
        x = float("nan") if p == 2 else 5.0 + p + 0.01 * k
        data += struct.pack("<dddBxH", x, -1.0 * p, 0.5, 10 * p, p)
    msg.data = data
    return msg


def write_bags(odometry_bag, two_clouds_bag):
    with odometry_bag as bag:
        t0 = rospy.Time(100, 0)
        static = TransformStamped()
        static.header.stamp = t0
        static.header.frame_id, static.child_frame_id = "base_link", "lidar"
        static.transform.translation.x, static.transform.translation.z = 1.0, 2.0
        static.transform.rotation.w = 1.0
        bag.write("/tf_static", TFMessage([static]), t0)
        for k in range(7):
            stamp = rospy.Time(100, k * 100000000)
            bag.write("/points", cloud(stamp, "lidar", k), stamp)
            if k < 5:
                odom_stamp = rospy.Time(100, k * 100000000 + 30000000)
                odom = Odometry()
                odom.header.stamp = odom_stamp
                odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
                odom.pose.pose.position.x = 10.0 * (odom_stamp.to_sec() - 100.0)
                odom.pose.pose.orientation.w = 1.0
                bag.write("/odom", odom, odom_stamp)
    with two_clouds_bag as bag:
        stamp = rospy.Time(100, 0)
        bag.write("/front", cloud(stamp, "front", 0), stamp)
        bag.write("/rear", cloud(stamp, "rear", 0), stamp)


def main():
    out = sys.argv[1]
    write_bags(rosbag.Bag(os.path.join(out, "synthetic_odometry.bag"), "w"),
               rosbag.Bag(os.path.join(out, "synthetic_two_clouds.bag"), "w"))
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "client"))
    from ros2bag_writer import Ros2BagWriter, serialize
    with open(os.path.join(out, "synthetic_cloud.cdr"), "wb") as f:
        f.write(serialize(cloud(rospy.Time(100, 0), "lidar", 0)))
    write_bags(Ros2BagWriter(os.path.join(out, "synthetic_odometry_ros2")),
               Ros2BagWriter(os.path.join(out, "synthetic_two_clouds_ros2")))
    write_bags(Ros2BagWriter(os.path.join(out, "synthetic_odometry_mcap"), "mcap", "zstd"),
               Ros2BagWriter(os.path.join(out, "synthetic_two_clouds_mcap"), "mcap", ""))
    write_bags(Ros2BagWriter(os.path.join(out, "synthetic_odometry_mcap_lz4"), "mcap", "lz4"),
               Ros2BagWriter(os.path.join(out, "synthetic_two_clouds_mcap_lz4"), "mcap", "lz4"))
    write_bags(Ros2BagWriter(os.path.join(out, "synthetic_odometry_mcap_unchunked"), "mcap", "unchunked"),
               Ros2BagWriter(os.path.join(out, "synthetic_two_clouds_mcap_unchunked"), "mcap", "unchunked"))
    for mode in ("message", "file"):
        write_bags(Ros2BagWriter(os.path.join(out, "synthetic_odometry_zstd_" + mode), compression_mode=mode),
                   Ros2BagWriter(os.path.join(out, "synthetic_two_clouds_zstd_" + mode), compression_mode=mode))
    truncated = os.path.join(out, "synthetic_truncated_ros2")
    with Ros2BagWriter(truncated) as bag:
        bag.write("/points", cloud(rospy.Time(100, 0), "lidar", 0), rospy.Time(100, 0))
    db = sqlite3.connect(os.path.join(truncated, "synthetic_truncated_ros2_0.db3"))
    db.execute("UPDATE messages SET data = substr(data, 1, 60)")
    db.commit()
    db.close()


if __name__ == "__main__":
    main()

#!/usr/bin/python3
"""Converts frames of a KITTI tracking folder into a ROS 1 or ROS 2 bag, as a robot would have recorded them.

The bag is a CONVERTED copy of the real KITTI frames (say so wherever it is used), laid out the way
KITTI bags usually are:

  /kitti/velo/pointcloud  sensor_msgs/PointCloud2  x, y, z, intensity (float32), frame velo_link
  /kitti/oxts/gps/fix     sensor_msgs/NavSatFix    the OXTS fix, covariance pos_accuracy^2 (diagonal)
  /kitti/oxts/imu         sensor_msgs/Imu          the OXTS roll, pitch, yaw as the orientation of
                                                   imu_link in ENU (yaw 0 = east)
  /tf                     tf2_msgs/TFMessage       world -> imu_link: the OXTS poses of the KITTI
                                                   devkit (Mercator, the first OXTS record = world)
   or /kitti/oxts/odom    nav_msgs/Odometry        the same poses (--odometry odom)
  /tf_static              tf2_msgs/TFMessage       imu_link -> velo_link: inverse of Tr_imu_velo

Every message of a frame has the frame's OXTS time stamp. The spurious (0, 0, 0, 0) last point
of the kitti-tracking PCDs is dropped, as the project's tracking reader does. A TF transform holds a unit quaternion,
so the calibration's rotation (rounded to 7 digits in calib/SSSS.txt, not quite orthonormal)
arrives as the nearest rotation.

With --format ros2 (sqlite3 storage) or ros2-mcap (MCAP storage) the output is a ROS 2 bag
folder (rosbag2, CDR messages of the same types; client/ros2bag_writer.py) instead of a ROS 1 bag
file.

Usage: kitti_to_rosbag.py TRACKING_FOLDER OUT.bag|OUT_FOLDER [--first N] [--count N]
                          [--odometry tf|odom] [--compression none|bz2|lz4|zstd]
                          [--format ros1|ros2|ros2-mcap] [--max-points N]
Needs Debian's python3-rosbag, python3-sensor-msgs, python3-nav-msgs, python3-tf2-msgs.
"""

import argparse
import calendar
import glob
import lzma
import math
import os
import sys

import numpy as np
import rosbag
import rospy
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, NavSatFix, NavSatStatus, PointCloud2, PointField
from tf2_msgs.msg import TFMessage

EARTH_RADIUS_M = 6378137.0


def fail(message):
    sys.exit("kitti_to_rosbag: " + message)


def read_pcd(path):
    """The points of a binary PCD with fields x y z intensity (float32) as an (N, 4) array."""
    opener = lzma.open if path.endswith(".xz") else open
    with opener(path, "rb") as f:
        data = f.read()
    header = {}
    offset = 0
    while True:
        end = data.find(b"\n", offset)
        if end < 0:
            fail(path + ": no DATA line")
        line = data[offset:end].decode("ascii").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, _, value = line.partition(" ")
        header[key] = value.split()
        if key == "DATA":
            break
    if header.get("FIELDS") != ["x", "y", "z", "intensity"] or header.get("TYPE") != ["F"] * 4 \
            or header.get("SIZE") != ["4"] * 4 or header["DATA"] != ["binary"]:
        fail(path + ": expected a binary PCD with float32 fields x y z intensity")
    points = int(header["POINTS"][0])
    array = np.frombuffer(data, dtype="<f4", count=points * 4, offset=offset).reshape(points, 4)
    # The kitti-tracking PCDs end with a spurious (0, 0, 0, 0) point from their conversion.
    if points > 0 and not array[-1].any():
        array = array[:-1]
    return array


def read_tr_imu_velo(calib_path):
    with open(calib_path) as f:
        for line in f:
            name, _, values = line.partition(":")
            if name.strip() in ("Tr_imu_velo", "Tr_imu_to_velo"):
                m = np.eye(4)
                m[:3, :] = np.array([float(v) for v in values.split()]).reshape(3, 4)
                return m
    fail(calib_path + ": no Tr_imu_to_velo line")


def parse_stamp(text):
    """'YYYY-MM-DD hh:mm:ss.fffffffff' (UTC) as a rospy.Time with the nanoseconds of the text."""
    whole, _, fraction = text.strip().partition(".")
    seconds = calendar.timegm((int(whole[0:4]), int(whole[5:7]), int(whole[8:10]),
                               int(whole[11:13]), int(whole[14:16]), int(whole[17:19])))
    nanoseconds = int((fraction + "000000000")[:9])
    return rospy.Time(seconds, nanoseconds)


def rotation_rpy(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def quaternion(r):
    """(x, y, z, w) of the rotation nearest to the 3x3 matrix r (Shepperd's method, normalised)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > max(r[0, 0], r[1, 1], r[2, 2]):
        s = math.sqrt(trace + 1.0) * 2
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] >= r[1, 1] and r[0, 0] >= r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] >= r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    norm = math.sqrt(sum(v * v for v in q))
    return [v / norm for v in q]


def oxts_world_pose(record, scale):
    """The KITTI devkit's pose of the IMU: Mercator position at `scale`, Rz(yaw) Ry(pitch) Rx(roll)."""
    lat, lon, alt, roll, pitch, yaw = record[:6]
    t = np.eye(4)
    t[:3, :3] = rotation_rpy(roll, pitch, yaw)
    t[0, 3] = scale * lon * math.pi * EARTH_RADIUS_M / 180.0
    t[1, 3] = scale * EARTH_RADIUS_M * math.log(math.tan((90.0 + lat) * math.pi / 360.0))
    t[2, 3] = alt
    return t


def transform_msg(parent, child, stamp, t):
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = parent
    msg.child_frame_id = child
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = t[:3, 3]
    q = quaternion(t[:3, :3])
    (msg.transform.rotation.x, msg.transform.rotation.y, msg.transform.rotation.z,
     msg.transform.rotation.w) = q
    return msg


def cloud_msg(points, stamp):
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = "velo_link"
    msg.height = 1
    msg.width = points.shape[0]
    msg.fields = [PointField(name, 4 * i, PointField.FLOAT32, 1)
                  for i, name in enumerate(["x", "y", "z", "intensity"])]
    msg.is_bigendian = False
    msg.point_step = 16
    msg.row_step = 16 * points.shape[0]
    msg.is_dense = True
    msg.data = points.astype("<f4").tobytes()
    return msg


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("tracking", help="KITTI tracking folder (pcd/, calib/SSSS.txt, oxts*/)")
    parser.add_argument("bag", help="the bag to write (ros2: its folder)")
    parser.add_argument("--first", type=int, default=0, help="position of the first scan (name order)")
    parser.add_argument("--count", type=int, default=10, help="number of scans")
    parser.add_argument("--max-points", type=int, default=0,
                        help="keep only the first N points of each scan (0: all; small bags for seeds and tests)")
    parser.add_argument("--odometry", choices=["tf", "odom"], default="tf")
    parser.add_argument("--compression", choices=["none", "bz2", "lz4", "zstd"], default="lz4",
                        help="chunk compression: none, bz2 or lz4 in a ROS 1 bag, none, lz4 or zstd in MCAP")
    parser.add_argument("--format", choices=["ros1", "ros2", "ros2-mcap"], default="ros1",
                        help="ros2: rosbag2 in sqlite3 storage (uncompressed); ros2-mcap: in MCAP storage")
    args = parser.parse_args()

    scans = sorted(glob.glob(os.path.join(args.tracking, "pcd", "*.pcd*")))
    calibs = sorted(glob.glob(os.path.join(args.tracking, "calib", "*.txt")))
    oxts_dirs = sorted(glob.glob(os.path.join(args.tracking, "oxts*")))
    if not scans or not calibs or not oxts_dirs:
        fail(args.tracking + ": expected pcd/*.pcd[.xz], calib/SSSS.txt and an oxts* folder")
    scans = scans[args.first:args.first + args.count]
    if not scans:
        fail("--first %d: the folder has fewer scans" % args.first)
    oxts_dir = oxts_dirs[0]
    with open(os.path.join(oxts_dir, "timestamps.txt")) as f:
        stamps = [parse_stamp(line) for line in f if line.strip()]
    records = []
    for path in sorted(glob.glob(os.path.join(oxts_dir, "data", "*.txt"))):
        with open(path) as f:
            records.append([float(v) for v in f.read().split()])
    if not records:
        fail(oxts_dir + "/data: no OXTS records")
    scale = math.cos(records[0][0] * math.pi / 180.0)
    world_imu0_inv = np.linalg.inv(oxts_world_pose(records[0], scale))
    t_imu_velo = np.linalg.inv(read_tr_imu_velo(calibs[0]))

    if args.format.startswith("ros2"):
        from ros2bag_writer import Ros2BagWriter
        if args.format == "ros2-mcap" and args.compression == "bz2":
            fail("--compression bz2: MCAP chunks are none, lz4 or zstd")
        writer = Ros2BagWriter(args.bag, "mcap" if args.format == "ros2-mcap" else "sqlite3",
                               "" if args.compression == "none" else args.compression)
    else:
        if args.compression == "zstd":
            fail("--compression zstd: ROS 1 bag chunks are none, bz2 or lz4")
        writer = rosbag.Bag(args.bag, "w", compression=args.compression)
    with writer as bag:
        for k, path in enumerate(scans):
            frame = int(os.path.basename(path).split(".")[0])
            if frame >= len(records) or frame >= len(stamps):
                fail(path + ": no OXTS record for frame %d" % frame)
            stamp, record = stamps[frame], records[frame]
            if k == 0:
                bag.write("/tf_static", TFMessage([transform_msg("imu_link", "velo_link", stamp,
                                                                 t_imu_velo)]), stamp)
            points = read_pcd(path)
            if args.max_points > 0:
                points = points[:args.max_points]
            bag.write("/kitti/velo/pointcloud", cloud_msg(points, stamp), stamp)

            fix = NavSatFix()
            fix.header.stamp = stamp
            fix.header.frame_id = "imu_link"
            fix.status.status = NavSatStatus.STATUS_FIX
            fix.status.service = NavSatStatus.SERVICE_GPS
            fix.latitude, fix.longitude, fix.altitude = record[0], record[1], record[2]
            variance = record[23] ** 2  # pos_accuracy (m)
            fix.position_covariance = [variance, 0, 0, 0, variance, 0, 0, 0, variance]
            fix.position_covariance_type = NavSatFix.COVARIANCE_TYPE_DIAGONAL_KNOWN
            bag.write("/kitti/oxts/gps/fix", fix, stamp)

            imu = Imu()
            imu.header.stamp = stamp
            imu.header.frame_id = "imu_link"
            q = quaternion(rotation_rpy(record[3], record[4], record[5]))
            imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = q
            imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = record[17:20]
            imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = record[11:14]
            bag.write("/kitti/oxts/imu", imu, stamp)

            t_imu0_imu = world_imu0_inv @ oxts_world_pose(record, scale)
            if args.odometry == "tf":
                bag.write("/tf", TFMessage([transform_msg("world", "imu_link", stamp, t_imu0_imu)]), stamp)
            else:
                odom = Odometry()
                odom.header.stamp = stamp
                odom.header.frame_id = "world"
                odom.child_frame_id = "imu_link"
                pose = transform_msg("world", "imu_link", stamp, t_imu0_imu).transform
                odom.pose.pose.position.x = pose.translation.x
                odom.pose.pose.position.y = pose.translation.y
                odom.pose.pose.position.z = pose.translation.z
                odom.pose.pose.orientation = pose.rotation
                bag.write("/kitti/oxts/odom", odom, stamp)
    print("kitti_to_rosbag: wrote %d CONVERTED KITTI frames (%s .. %s) to %s (%s)" %
          (len(scans), os.path.basename(scans[0]), os.path.basename(scans[-1]), args.bag, args.format))


if __name__ == "__main__":
    main()

// Fuzz target: ROS 2 bags. The first byte picks the input:
// - even: the rest is one CDR-encoded sensor_msgs/PointCloud2 message: DecodeCloudCdr, then
//   ScanFromCloud on what it accepts;
// - odd: the rest is an MCAP file (written to a scratch file, OpenRos2Bag takes a path): every
//   topic's messages read as their type (transforms, odometry, fixes, orientations), every cloud
//   listed, read and turned into a Scan.
//
// Properties beyond "no crash": open and decode errors carry the documented codes with a
// message; a decoded cloud's data is as long as its sequence said (bounded by the input); a
// bag's reads that fail say why; a Scan from a cloud has finite points, and one ring per point
// or none.
#include <cmath>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "readers/rosbag/ros2_bag.h"
#include "readers/rosbag/ros_bag.h"
#include "tests/fuzz/fuzz_check.h"

namespace mapserver::fuzz {
namespace {

namespace rosbag_io = readers::rosbag_io;

void CheckScan(const rosbag_io::BagCloud& cloud) {
  StatusOr<Scan> scan = readers::ScanFromCloud(cloud, "fuzz cloud");
  if (!scan.ok()) {
    RequireDocumentedError(scan.status(), {StatusCode::kInvalidArgument, StatusCode::kDataLoss}, "ScanFromCloud");
    return;
  }
  Require(scan->ring.empty() || scan->ring.size() == scan->size(), "one ring per point or none");
  for (const PointXYZI& p : scan->points_sensor) {
    Require(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z), "finite points");
  }
}

void FuzzCloud(std::span<const uint8_t> message) {
  StatusOr<rosbag_io::BagCloud> cloud = readers::DecodeCloudCdr(message);
  if (!cloud.ok()) {
    RequireDocumentedError(cloud.status(), {StatusCode::kInvalidArgument, StatusCode::kDataLoss}, "DecodeCloudCdr");
    return;
  }
  Require(cloud->data.size() <= message.size(), "cloud data within the message");
  CheckScan(*cloud);
}

// A failed read must say why.
void RequireReason(bool ok, const std::string& error, const char* call) {
  Require(ok || !error.empty(), call);
}

void FuzzMcap(std::string_view file) {
  static const ScratchFile scratch(".mcap");
  if (!scratch.Write(file)) return;
  StatusOr<std::unique_ptr<rosbag_io::BagReader>> bag = readers::OpenRos2Bag(scratch.path());
  if (!bag.ok()) {
    RequireDocumentedError(bag.status(),
                           {StatusCode::kNotFound, StatusCode::kDataLoss, StatusCode::kUnimplemented,
                            StatusCode::kInvalidArgument},
                           "OpenRos2Bag");
    return;
  }
  for (const rosbag_io::BagTopic& topic : (*bag)->Topics()) {
    std::string error;
    std::vector<rosbag_io::BagTransform> transforms;
    std::vector<rosbag_io::BagFix> fixes;
    std::vector<rosbag_io::BagOrientation> orientations;
    std::vector<double> stamps;
    if (topic.type == rosbag_io::kTfMessageType) {
      RequireReason((*bag)->ReadTransforms(topic.name, &transforms, &error), error, "ReadTransforms says why");
    } else if (topic.type == rosbag_io::kOdometryType) {
      RequireReason((*bag)->ReadOdometry(topic.name, &transforms, &error), error, "ReadOdometry says why");
    } else if (topic.type == rosbag_io::kNavSatFixType) {
      RequireReason((*bag)->ReadFixes(topic.name, &fixes, &error), error, "ReadFixes says why");
    } else if (topic.type == rosbag_io::kImuType) {
      RequireReason((*bag)->ReadOrientations(topic.name, &orientations, &error), error, "ReadOrientations says why");
    } else if (topic.type == rosbag_io::kPointCloud2Type) {
      const bool listed = (*bag)->ListClouds(topic.name, &stamps, &error);
      RequireReason(listed, error, "ListClouds says why");
      for (size_t i = 0; listed && i < stamps.size() && i < 16; ++i) {
        rosbag_io::BagCloud cloud;
        const bool read = (*bag)->ReadCloud(topic.name, i, &cloud, &error);
        RequireReason(read, error, "ReadCloud says why");
        if (read) CheckScan(cloud);
      }
    } else {
      // Another type: reading it as a transform topic is refused, with a reason.
      Require(!(*bag)->ReadTransforms(topic.name, &transforms, &error) && !error.empty(),
              "a topic of another type is refused");
    }
  }
}

}  // namespace
}  // namespace mapserver::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::span<const uint8_t> rest(data + 1, size - 1);
  if (data[0] % 2 == 0) {
    mapserver::fuzz::FuzzCloud(rest);
  } else {
    mapserver::fuzz::FuzzMcap(mapserver::fuzz::AsBytes(rest.data(), rest.size()));
  }
  return 0;
}

// A ROS 1 bag read with Debian's rosbag_storage (any chunk compression it reads: none, bz2, lz4)
// as a BagReader (bag_reader.h).
//
// This header and ros_bag_io.cc are C++17 on purpose: the generated ROS 1 message headers do not
// compile as C++20 (std::allocator<void>::rebind), so nothing of the project (C++20) is included
// here.
// Thread-safety: one BagFile is used from one thread at a time.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "readers/rosbag/bag_reader.h"

namespace mapserver::readers::rosbag_io {

class BagFile final : public BagReader {
 public:
  // nullptr and `*error` set when `path` does not open as a bag.
  static std::unique_ptr<BagFile> Open(const std::string& path, std::string* error);
  ~BagFile() override;
  BagFile(const BagFile&) = delete;
  BagFile& operator=(const BagFile&) = delete;

  std::string Format() const override { return "ROS 1"; }
  std::vector<BagTopic> Topics() const override;
  bool ReadTransforms(const std::string& topic, std::vector<BagTransform>* out, std::string* error) override;
  bool ReadOdometry(const std::string& topic, std::vector<BagTransform>* out, std::string* error) override;
  bool ReadFixes(const std::string& topic, std::vector<BagFix>* out, std::string* error) override;
  bool ReadOrientations(const std::string& topic, std::vector<BagOrientation>* out, std::string* error) override;
  bool ListClouds(const std::string& topic, std::vector<double>* stamps_s, std::string* error) override;
  bool ReadCloud(const std::string& topic, size_t index, BagCloud* out, std::string* error) override;

 private:
  struct State;
  explicit BagFile(std::unique_ptr<State> state);
  std::unique_ptr<State> state_;
};

}  // namespace mapserver::readers::rosbag_io

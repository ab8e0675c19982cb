#include "readers/rosbag/ros_bag_io.h"

#include <geometry_msgs/TransformStamped.h>
#include <nav_msgs/Odometry.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <sensor_msgs/Imu.h>
#include <sensor_msgs/NavSatFix.h>
#include <sensor_msgs/PointCloud2.h>
#include <tf2_msgs/TFMessage.h>

#include <exception>
#include <map>
#include <utility>

namespace mapserver::readers::rosbag_io {
namespace {

double Seconds(const ros::Time& t) { return static_cast<double>(t.sec) + static_cast<double>(t.nsec) * 1e-9; }

BagTransform FromTransformStamped(const geometry_msgs::TransformStamped& m) {
  BagTransform out;
  out.stamp_s = Seconds(m.header.stamp);
  out.parent = m.header.frame_id;
  out.child = m.child_frame_id;
  out.translation = {m.transform.translation.x, m.transform.translation.y, m.transform.translation.z};
  out.rotation_xyzw = {m.transform.rotation.x, m.transform.rotation.y, m.transform.rotation.z,
                       m.transform.rotation.w};
  return out;
}

std::string Where(const std::string& topic, size_t index) {
  return topic + " message " + std::to_string(index) + ": ";
}

// Calls `each(message, index)` for every message of `topic` deserialised as `Message`.
template <typename Message, typename Each>
bool ForEach(rosbag::Bag& bag, const std::string& topic, std::string* error, Each each) {
  try {
    rosbag::View view(bag, rosbag::TopicQuery(topic));
    size_t index = 0;
    for (const rosbag::MessageInstance& m : view) {
      if (m.getDataType() != ros::message_traits::datatype<Message>()) {
        *error = Where(topic, index) + "is a " + m.getDataType() + ", expected a " +
                 ros::message_traits::datatype<Message>();
        return false;
      }
      boost::shared_ptr<Message> message = m.instantiate<Message>();
      if (!message) {
        *error = Where(topic, index) + "does not read as a " + ros::message_traits::datatype<Message>();
        return false;
      }
      each(*message, index);
      ++index;
    }
    return true;
  } catch (const std::exception& e) {
    *error = topic + ": " + e.what();
    return false;
  }
}

}  // namespace

struct BagFile::State {
  rosbag::Bag bag;
  // Per PointCloud2 topic: a view and its messages, for random access by index.
  struct Clouds {
    std::unique_ptr<rosbag::View> view;
    std::vector<rosbag::MessageInstance> messages;
  };
  std::map<std::string, Clouds> clouds;

  const Clouds* CloudsOf(const std::string& topic, std::string* error) {
    auto it = clouds.find(topic);
    if (it != clouds.end()) return &it->second;
    try {
      Clouds c;
      c.view = std::make_unique<rosbag::View>(bag, rosbag::TopicQuery(topic));
      for (const rosbag::MessageInstance& m : *c.view) {
        if (m.getDataType() != ros::message_traits::datatype<sensor_msgs::PointCloud2>()) {
          *error = Where(topic, c.messages.size()) + "is a " + m.getDataType() + ", expected a sensor_msgs/PointCloud2";
          return nullptr;
        }
        c.messages.push_back(m);
      }
      return &clouds.emplace(topic, std::move(c)).first->second;
    } catch (const std::exception& e) {
      *error = topic + ": " + e.what();
      return nullptr;
    }
  }
};

BagFile::BagFile(std::unique_ptr<State> state) : state_(std::move(state)) {}
BagFile::~BagFile() = default;

std::unique_ptr<BagFile> BagFile::Open(const std::string& path, std::string* error) {
  auto state = std::make_unique<State>();
  try {
    state->bag.open(path, rosbag::bagmode::Read);
  } catch (const std::exception& e) {
    *error = path + ": not a readable ROS 1 bag: " + e.what();
    return nullptr;
  }
  return std::unique_ptr<BagFile>(new BagFile(std::move(state)));
}

std::vector<BagTopic> BagFile::Topics() const {
  std::map<std::string, BagTopic> by_name;
  try {
    rosbag::View view(state_->bag);
    for (const rosbag::ConnectionInfo* c : view.getConnections()) {
      BagTopic& topic = by_name[c->topic];
      topic.name = c->topic;
      topic.type = c->datatype;
    }
    for (auto& [name, topic] : by_name) {
      rosbag::View of_topic(state_->bag, rosbag::TopicQuery(name));
      topic.messages = of_topic.size();
    }
  } catch (const std::exception&) {
    // An unreadable index leaves the topics found so far.
  }
  std::vector<BagTopic> out;
  for (auto& [name, topic] : by_name) out.push_back(std::move(topic));
  return out;
}

bool BagFile::ReadTransforms(const std::string& topic, std::vector<BagTransform>* out, std::string* error) {
  return ForEach<tf2_msgs::TFMessage>(state_->bag, topic, error, [out](const tf2_msgs::TFMessage& m, size_t) {
    for (const geometry_msgs::TransformStamped& t : m.transforms) out->push_back(FromTransformStamped(t));
  });
}

bool BagFile::ReadOdometry(const std::string& topic, std::vector<BagTransform>* out, std::string* error) {
  return ForEach<nav_msgs::Odometry>(state_->bag, topic, error, [out](const nav_msgs::Odometry& m, size_t) {
    BagTransform t;
    t.stamp_s = Seconds(m.header.stamp);
    t.parent = m.header.frame_id;
    t.child = m.child_frame_id;
    t.translation = {m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z};
    t.rotation_xyzw = {m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z,
                       m.pose.pose.orientation.w};
    out->push_back(std::move(t));
  });
}

bool BagFile::ReadFixes(const std::string& topic, std::vector<BagFix>* out, std::string* error) {
  return ForEach<sensor_msgs::NavSatFix>(state_->bag, topic, error, [out](const sensor_msgs::NavSatFix& m, size_t) {
    BagFix f;
    f.stamp_s = Seconds(m.header.stamp);
    f.frame = m.header.frame_id;
    f.status = m.status.status;
    f.latitude_deg = m.latitude;
    f.longitude_deg = m.longitude;
    f.altitude_m = m.altitude;
    for (size_t i = 0; i < 9; ++i) f.position_covariance[i] = m.position_covariance[i];
    f.covariance_type = m.position_covariance_type;
    out->push_back(std::move(f));
  });
}

bool BagFile::ReadOrientations(const std::string& topic, std::vector<BagOrientation>* out, std::string* error) {
  return ForEach<sensor_msgs::Imu>(state_->bag, topic, error, [out](const sensor_msgs::Imu& m, size_t) {
    BagOrientation o;
    o.stamp_s = Seconds(m.header.stamp);
    o.frame = m.header.frame_id;
    o.rotation_xyzw = {m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w};
    o.orientation_covariance_0 = m.orientation_covariance[0];
    out->push_back(std::move(o));
  });
}

bool BagFile::ListClouds(const std::string& topic, std::vector<double>* stamps_s, std::string* error) {
  const State::Clouds* clouds = state_->CloudsOf(topic, error);
  if (clouds == nullptr) return false;
  stamps_s->clear();
  for (size_t i = 0; i < clouds->messages.size(); ++i) {
    try {
      // A PointCloud2 starts with its std_msgs/Header (seq, stamp.sec, stamp.nsec, little
      // endian): read from the serialised bytes, without deserialising the points.
      const rosbag::MessageInstance& m = clouds->messages[i];
      std::vector<uint8_t> bytes(m.size());
      ros::serialization::OStream stream(bytes.data(), static_cast<uint32_t>(bytes.size()));
      m.write(stream);
      if (bytes.size() < 12) {
        *error = Where(topic, i) + "is too short for a header";
        return false;
      }
      auto u32 = [&bytes](size_t at) {
        return static_cast<uint32_t>(bytes[at]) | static_cast<uint32_t>(bytes[at + 1]) << 8 |
               static_cast<uint32_t>(bytes[at + 2]) << 16 | static_cast<uint32_t>(bytes[at + 3]) << 24;
      };
      stamps_s->push_back(Seconds(ros::Time(u32(4), u32(8))));
    } catch (const std::exception& e) {
      *error = Where(topic, i) + e.what();
      return false;
    }
  }
  return true;
}

bool BagFile::ReadCloud(const std::string& topic, size_t index, BagCloud* out, std::string* error) {
  const State::Clouds* clouds = state_->CloudsOf(topic, error);
  if (clouds == nullptr) return false;
  if (index >= clouds->messages.size()) {
    *error = topic + ": no message " + std::to_string(index) + " (the topic has " +
             std::to_string(clouds->messages.size()) + ")";
    return false;
  }
  try {
    boost::shared_ptr<sensor_msgs::PointCloud2> m = clouds->messages[index].instantiate<sensor_msgs::PointCloud2>();
    if (!m) {
      *error = Where(topic, index) + "does not read as a sensor_msgs/PointCloud2";
      return false;
    }
    out->stamp_s = Seconds(m->header.stamp);
    out->frame = m->header.frame_id;
    out->height = m->height;
    out->width = m->width;
    out->point_step = m->point_step;
    out->row_step = m->row_step;
    out->is_bigendian = m->is_bigendian != 0;
    out->fields.clear();
    for (const sensor_msgs::PointField& f : m->fields) out->fields.push_back({f.name, f.offset, f.datatype, f.count});
    out->data = std::move(m->data);
    return true;
  } catch (const std::exception& e) {
    *error = Where(topic, index) + e.what();
    return false;
  }
}

}  // namespace mapserver::readers::rosbag_io

#include "readers/rosbag/ros2_bag.h"

#include <sqlite3.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <functional>
#include <fstream>
#include <map>
#include <span>
#include <string_view>
#include <utility>
#include <vector>

#include "readers/rosbag/cdr.h"
#include "readers/rosbag/ros2_storage.h"

namespace mapserver::readers {
namespace {

namespace fs = std::filesystem;
using rosbag_io::BagCloud;
using rosbag_io::BagFix;
using rosbag_io::BagOrientation;
using rosbag_io::BagTopic;
using rosbag_io::BagTransform;

constexpr const char* kPointCloud2 = rosbag_io::kPointCloud2Type;
constexpr const char* kOdometry = rosbag_io::kOdometryType;
constexpr const char* kNavSatFix = rosbag_io::kNavSatFixType;
constexpr const char* kImu = rosbag_io::kImuType;
constexpr const char* kTfMessage = rosbag_io::kTfMessageType;

struct DbCloser {
  void operator()(sqlite3* db) const { sqlite3_close(db); }
};
struct StatementFinalizer {
  void operator()(sqlite3_stmt* s) const { sqlite3_finalize(s); }
};
using Db = std::unique_ptr<sqlite3, DbCloser>;
using Statement = std::unique_ptr<sqlite3_stmt, StatementFinalizer>;

// A prepared statement, or nullptr and `*error` set.
Statement Prepare(sqlite3* db, const std::string& sql, const std::string& path, std::string* error) {
  sqlite3_stmt* raw = nullptr;
  if (sqlite3_prepare_v2(db, sql.c_str(), -1, &raw, nullptr) != SQLITE_OK) {
    *error = path + ": " + sqlite3_errmsg(db);
    sqlite3_finalize(raw);
    return nullptr;
  }
  return Statement(raw);
}

std::span<const uint8_t> BlobOf(sqlite3_stmt* s, int column) {
  const void* data = sqlite3_column_blob(s, column);
  const int bytes = sqlite3_column_bytes(s, column);
  if (data == nullptr || bytes <= 0) return {};
  return {static_cast<const uint8_t*>(data), static_cast<size_t>(bytes)};
}

std::string Where(const std::string& topic, size_t index) {
  return topic + " message " + std::to_string(index) + ": ";
}

struct Header {
  double stamp_s = 0.0;
  std::string frame;
};

Header ReadHeader(CdrReader& r) {
  Header h;
  const int32_t sec = r.I32("header.stamp.sec");
  const uint32_t nanosec = r.U32("header.stamp.nanosec");
  h.stamp_s = static_cast<double>(sec) + static_cast<double>(nanosec) * 1e-9;
  h.frame = r.String("header.frame_id");
  return h;
}

void ReadDoubles(CdrReader& r, std::span<double> out, const char* what) {
  for (double& v : out) v = r.F64(what);
}

void SkipDoubles(CdrReader& r, size_t n, const char* what) {
  for (size_t i = 0; i < n; ++i) r.F64(what);
}

// What geometry_msgs/TransformStamped and nav_msgs/Odometry start with: a header (stamp, parent
// frame), the child frame, then a Transform or Pose (translation / position, then rotation /
// orientation x, y, z, w).
BagTransform ReadStampedPose(CdrReader& r) {
  BagTransform t;
  const Header h = ReadHeader(r);
  t.stamp_s = h.stamp_s;
  t.parent = h.frame;
  t.child = r.String("child_frame_id");
  ReadDoubles(r, t.translation, "translation");
  ReadDoubles(r, t.rotation_xyzw, "rotation");
  return t;
}

// A bag file's name without its storage and compression extensions ("bag_0.db3.zstd" ->
// "bag_0").
std::string BareName(const fs::path& file) {
  std::string name = file.filename().string();
  for (const char* suffix : {".zstd", ".db3", ".mcap"}) {
    const std::string_view s(suffix);
    if (name.size() > s.size() && name.compare(name.size() - s.size(), s.size(), s) == 0) name.resize(name.size() - s.size());
  }
  return name;
}

// The split index of "name_<k>.db3" (or .mcap, with .zstd after either): k, or -1.
long SplitIndex(const fs::path& file) {
  const std::string stem = BareName(file);
  const size_t underscore = stem.rfind('_');
  if (underscore == std::string::npos || underscore + 1 == stem.size()) return -1;
  long k = 0;
  for (size_t i = underscore + 1; i < stem.size(); ++i) {
    if (!std::isdigit(static_cast<unsigned char>(stem[i])) || k > 100000000) return -1;
    k = k * 10 + (stem[i] - '0');
  }
  return k;
}

// A top-level value of rosbag2's metadata.yaml (storage_identifier, compression_format,
// compression_mode), "" when the file or the key is absent.
std::string MetadataValue(const fs::path& metadata, const std::string& key) {
  std::ifstream in(metadata);
  std::string line;
  while (std::getline(in, line)) {
    const size_t at = line.find(key + ":");
    if (at == std::string::npos) continue;
    std::string value = line.substr(at + key.size() + 1);
    value.erase(0, value.find_first_not_of(" \t'\""));
    value.erase(value.find_last_not_of(" \t'\"\r") + 1);
    return value;
  }
  return {};
}

bool EndsWith(const fs::path& file, const std::string& suffix) {
  const std::string name = file.filename().string();
  return name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool HasExtension(const fs::path& dir, const char* extension) {
  std::error_code ec;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    if (e.path().extension() == extension) return true;
  }
  return false;
}

}  // namespace

StatusOr<BagCloud> DecodeCloudCdr(std::span<const uint8_t> message) {
  StatusOr<CdrReader> reader = CdrReader::Open(message);
  if (!reader.ok()) return reader.status();
  CdrReader& r = *reader;
  BagCloud out;
  const Header h = ReadHeader(r);
  out.stamp_s = h.stamp_s;
  out.frame = h.frame;
  out.height = r.U32("height");
  out.width = r.U32("width");
  // A PointField is at least a name (4 bytes), an offset, a datatype and a count.
  const uint32_t fields = r.SequenceCount("fields", 13);
  for (uint32_t i = 0; i < fields && r.ok(); ++i) {
    rosbag_io::BagCloudField field;
    field.name = r.String("fields.name");
    field.offset = r.U32("fields.offset");
    field.datatype = r.U8("fields.datatype");
    field.count = r.U32("fields.count");
    out.fields.push_back(std::move(field));
  }
  out.is_bigendian = r.Bool("is_bigendian");
  out.point_step = r.U32("point_step");
  out.row_step = r.U32("row_step");
  const uint32_t bytes = r.SequenceCount("data", 1);
  const std::span<const uint8_t> data = r.Bytes(bytes, "data");
  out.data.assign(data.begin(), data.end());
  r.Bool("is_dense");
  if (!r.ok()) return DataLossError("does not read as a sensor_msgs/PointCloud2: " + r.error());
  return out;
}

namespace {

// rosbag2's sqlite3 storage: one or more .db3 files with the tables topics and messages.
class SqliteStorage final : public Ros2Storage {
 public:
  static StatusOr<std::unique_ptr<Ros2Storage>> Open(const std::vector<fs::path>& files) {
    std::unique_ptr<SqliteStorage> storage(new SqliteStorage());
    for (const fs::path& file : files) {
      sqlite3* raw = nullptr;
      const int rc = sqlite3_open_v2(file.c_str(), &raw, SQLITE_OPEN_READONLY, nullptr);
      Db db(raw);
      if (rc != SQLITE_OK) return NotFoundError(file.string() + ": cannot open: " + sqlite3_errstr(rc));
      MAPSERVER_RETURN_IF_ERROR(storage->AddFile(file.string(), db.get()));
      storage->files_.push_back({file.string(), std::move(db)});
    }
    return std::unique_ptr<Ros2Storage>(std::move(storage));
  }

  const std::map<std::string, TopicInfo>& topics() const override { return topics_; }

  bool ForEach(const std::string& topic, const MessageFn& each, std::string* error) override {
    return Scan(topic, error, [&each](size_t, int64_t, std::span<const uint8_t> data) { return each(data); });
  }

  bool Read(const std::string& topic, size_t index, std::vector<uint8_t>* bytes, std::string* error) override {
    auto rows = rows_.find(topic);
    if (rows == rows_.end()) {
      std::vector<std::pair<size_t, int64_t>> list;
      if (!Scan(topic, error, [&list](size_t file, int64_t id, std::span<const uint8_t>) {
            list.emplace_back(file, id);
            return true;
          })) {
        return false;
      }
      rows = rows_.emplace(topic, std::move(list)).first;
    }
    if (index >= rows->second.size()) {
      *error = topic + ": no message " + std::to_string(index) + " (the topic has " +
               std::to_string(rows->second.size()) + ")";
      return false;
    }
    const auto [file, id] = rows->second[index];
    const File& f = files_[file];
    Statement s = Prepare(f.db.get(), "SELECT data FROM messages WHERE id = ?", f.path, error);
    if (!s) return false;
    sqlite3_bind_int64(s.get(), 1, id);
    if (sqlite3_step(s.get()) != SQLITE_ROW) {
      *error = Where(topic, index) + "gone from " + f.path;
      return false;
    }
    const std::span<const uint8_t> data = BlobOf(s.get(), 0);
    bytes->assign(data.begin(), data.end());
    return true;
  }

 private:
  struct File {
    std::string path;
    Db db;
  };

  SqliteStorage() = default;

  Status AddFile(const std::string& path, sqlite3* db) {
    std::string error;
    Statement topics = Prepare(db, "SELECT id, name, type, serialization_format FROM topics", path, &error);
    Statement counts = topics ? Prepare(db, "SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id", path, &error)
                              : nullptr;
    if (!topics || !counts) {
      if (sqlite3_errcode(db) == SQLITE_NOTADB) return NotFoundError(path + ": not an SQLite database");
      return DataLossError(error + " (a rosbag2 database has the tables topics and messages)");
    }
    const size_t file = files_.size();
    std::map<int64_t, std::string> names;
    while (sqlite3_step(topics.get()) == SQLITE_ROW) {
      const auto text = [&](int column) {
        const unsigned char* t = sqlite3_column_text(topics.get(), column);
        return t != nullptr ? std::string(reinterpret_cast<const char*>(t)) : std::string();
      };
      const int64_t id = sqlite3_column_int64(topics.get(), 0);
      TopicInfo& topic = topics_[text(1)];
      topic.type = Ros1TypeName(text(2));
      topic.encoding = text(3);
      ids_[text(1)].emplace_back(file, id);
      names[id] = text(1);
    }
    while (sqlite3_step(counts.get()) == SQLITE_ROW) {
      const auto name = names.find(sqlite3_column_int64(counts.get(), 0));
      if (name != names.end()) topics_[name->second].messages += static_cast<uint64_t>(sqlite3_column_int64(counts.get(), 1));
    }
    return Status::Ok();
  }

  // Calls each(file, message id, data) for every message of `topic` in record order until it
  // returns false.
  template <typename Each>
  bool Scan(const std::string& topic, std::string* error, Each each) {
    for (const auto& [file, topic_id] : ids_[topic]) {
      const File& f = files_[file];
      Statement s = Prepare(f.db.get(), "SELECT id, data FROM messages WHERE topic_id = ? ORDER BY timestamp, id",
                            f.path, error);
      if (!s) return false;
      sqlite3_bind_int64(s.get(), 1, topic_id);
      int rc = SQLITE_ROW;
      while ((rc = sqlite3_step(s.get())) == SQLITE_ROW) {
        if (!each(file, sqlite3_column_int64(s.get(), 0), BlobOf(s.get(), 1))) return true;
      }
      if (rc != SQLITE_DONE) {
        *error = f.path + ": " + sqlite3_errmsg(f.db.get());
        return false;
      }
    }
    return true;
  }

  std::vector<File> files_;
  std::map<std::string, TopicInfo> topics_;
  std::map<std::string, std::vector<std::pair<size_t, int64_t>>> ids_;   // (file, topic id) per topic
  std::map<std::string, std::vector<std::pair<size_t, int64_t>>> rows_;  // (file, message id) per topic
};

// The BagReader of a ROS 2 storage: decodes its CDR messages.
class Ros2Bag final : public rosbag_io::BagReader {
 public:
  explicit Ros2Bag(std::unique_ptr<Ros2Storage> storage) : storage_(std::move(storage)) {}

  std::string Format() const override { return "ROS 2"; }

  std::vector<BagTopic> Topics() const override {
    std::vector<BagTopic> out;
    for (const auto& [name, topic] : storage_->topics()) out.push_back({name, topic.type, topic.messages});
    return out;
  }

  bool ReadTransforms(const std::string& topic, std::vector<BagTransform>* out, std::string* error) override {
    return ForEach(topic, kTfMessage, error, [out](CdrReader& r) {
      // A TransformStamped is at least a header (12 bytes), a child frame (4) and 7 doubles.
      const uint32_t n = r.SequenceCount("transforms", 72);
      for (uint32_t i = 0; i < n && r.ok(); ++i) {
        out->push_back(ReadStampedPose(r));
      }
    });
  }

  bool ReadOdometry(const std::string& topic, std::vector<BagTransform>* out, std::string* error) override {
    return ForEach(topic, kOdometry, error, [out](CdrReader& r) {
      BagTransform t = ReadStampedPose(r);
      SkipDoubles(r, 36, "pose.covariance");
      SkipDoubles(r, 6 + 36, "twist");
      if (r.ok()) out->push_back(std::move(t));
    });
  }

  bool ReadFixes(const std::string& topic, std::vector<BagFix>* out, std::string* error) override {
    return ForEach(topic, kNavSatFix, error, [out](CdrReader& r) {
      BagFix f;
      const Header h = ReadHeader(r);
      f.stamp_s = h.stamp_s;
      f.frame = h.frame;
      f.status = r.I8("status.status");
      r.U16("status.service");
      f.latitude_deg = r.F64("latitude");
      f.longitude_deg = r.F64("longitude");
      f.altitude_m = r.F64("altitude");
      ReadDoubles(r, f.position_covariance, "position_covariance");
      f.covariance_type = r.U8("position_covariance_type");
      if (r.ok()) out->push_back(std::move(f));
    });
  }

  bool ReadOrientations(const std::string& topic, std::vector<BagOrientation>* out, std::string* error) override {
    return ForEach(topic, kImu, error, [out](CdrReader& r) {
      BagOrientation o;
      const Header h = ReadHeader(r);
      o.stamp_s = h.stamp_s;
      o.frame = h.frame;
      ReadDoubles(r, o.rotation_xyzw, "orientation");
      o.orientation_covariance_0 = r.F64("orientation_covariance");
      SkipDoubles(r, 8 + 3 + 9 + 3 + 9, "angular_velocity, linear_acceleration");
      if (r.ok()) out->push_back(std::move(o));
    });
  }

  bool ListClouds(const std::string& topic, std::vector<double>* stamps_s, std::string* error) override {
    stamps_s->clear();
    return ForEach(topic, kPointCloud2, error, [stamps_s](CdrReader& r) {
      const Header h = ReadHeader(r);
      if (r.ok()) stamps_s->push_back(h.stamp_s);
    });
  }

  bool ReadCloud(const std::string& topic, size_t index, BagCloud* out, std::string* error) override {
    if (!Check(topic, kPointCloud2, error)) return false;
    std::vector<uint8_t> bytes;
    if (!storage_->Read(topic, index, &bytes, error)) return false;
    StatusOr<BagCloud> cloud = DecodeCloudCdr(bytes);
    if (!cloud.ok()) {
      *error = Where(topic, index) + cloud.status().message();
      return false;
    }
    *out = std::move(*cloud);
    return true;
  }

 private:
  // Whether `topic` is in the storage with `type` in CDR; else false and `*error`.
  bool Check(const std::string& topic, const char* type, std::string* error) const {
    const auto t = storage_->topics().find(topic);
    if (t == storage_->topics().end()) {
      *error = topic + ": not in the bag";
      return false;
    }
    if (t->second.type != type) {
      *error = topic + ": is a " + t->second.type + ", expected a " + type;
      return false;
    }
    if (t->second.encoding != "cdr") {
      *error = topic + ": serialization format '" + t->second.encoding + "', only cdr is read";
      return false;
    }
    return true;
  }

  // Calls each(reader) for every message of `topic` in record order, after checking the topic's
  // type and format; false and `*error` on the first message that does not decode.
  template <typename Each>
  bool ForEach(const std::string& topic, const char* type, std::string* error, Each each) {
    if (!Check(topic, type, error)) return false;
    size_t index = 0;
    std::string failure;
    const bool read = storage_->ForEach(topic, [&](std::span<const uint8_t> data) {
      StatusOr<CdrReader> reader = CdrReader::Open(data);
      if (!reader.ok()) {
        failure = Where(topic, index) + reader.status().message();
        return false;
      }
      each(*reader);
      if (!reader->ok()) {
        failure = Where(topic, index) + "does not read as a " + type + ": " + reader->error();
        return false;
      }
      ++index;
      return true;
    }, error);
    if (!read) return false;
    if (!failure.empty()) {
      *error = failure;
      return false;
    }
    return true;
  }

  std::unique_ptr<Ros2Storage> storage_;
};

bool IsRosbag2Metadata(const fs::path& file) {
  std::ifstream in(file);
  std::string line;
  while (std::getline(in, line)) {
    if (line.find("rosbag2_bagfile_information:") != std::string::npos) return true;
  }
  return false;
}

bool StartsLikeMcap(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  char magic[8] = {};
  in.read(magic, 8);
  return in.gcount() == 8 && std::string(magic, 8) == "\x89MCAP0\r\n";
}

bool StartsLikeSqlite(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  char magic[16] = {};
  in.read(magic, 16);
  return in.gcount() == 16 && std::string(magic, 16) == std::string("SQLite format 3\0", 16);
}

}  // namespace

bool LooksLikeRos2Bag(const std::string& path) {
  std::error_code ec;
  const fs::path p(path);
  if (fs::is_directory(p, ec)) {
    return IsRosbag2Metadata(p / "metadata.yaml") || HasExtension(p, ".db3") || HasExtension(p, ".mcap");  // .zstd files come with a metadata.yaml
  }
  if (p.extension() == ".db3") return StartsLikeSqlite(p);
  return p.extension() == ".mcap" && StartsLikeMcap(p);
}

StatusOr<std::unique_ptr<rosbag_io::BagReader>> OpenRos2Bag(const std::string& path) {
  std::error_code ec;
  const fs::path p(path);
  std::vector<fs::path> files;
  bool mcap = false, file_compressed = false, message_compressed = false;
  if (!fs::is_directory(p, ec)) {
    if (!fs::is_regular_file(p, ec)) return NotFoundError(path + ": no such ROS 2 bag");
    files = {p};
    mcap = p.extension() == ".mcap";
  } else {
    const fs::path metadata = p / "metadata.yaml";
    std::string storage = MetadataValue(metadata, "storage_identifier");
    const std::string compression = MetadataValue(metadata, "compression_format");
    std::string mode = MetadataValue(metadata, "compression_mode");
    std::transform(mode.begin(), mode.end(), mode.begin(), [](unsigned char c) { return std::tolower(c); });
    if (!compression.empty() && compression != "zstd") {
      return UnimplementedError(path + ": rosbag2 compression_format '" + compression + "' is not read (zstd is)");
    }
    if (!compression.empty() && mode != "file" && mode != "message") {
      return UnimplementedError(path + ": rosbag2 compression_mode '" + mode + "' is not read (file and message are)");
    }
    file_compressed = !compression.empty() && mode == "file";
    message_compressed = !compression.empty() && mode == "message";
    const std::string zstd = file_compressed ? ".zstd" : "";
    if (storage.empty()) storage = HasExtension(p, ".mcap") && !HasExtension(p, ".db3") ? "mcap" : "sqlite3";
    if (storage != "sqlite3" && storage != "mcap") {
      return UnimplementedError(path + ": rosbag2 storage '" + storage + "' is not read (sqlite3 and mcap are)");
    }
    mcap = storage == "mcap";
    const std::string extension = (mcap ? ".mcap" : ".db3") + zstd;
    for (const fs::directory_entry& e : fs::directory_iterator(p, ec)) {
      if (EndsWith(e.path(), extension)) files.push_back(e.path());
    }
    std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) {
      const long ka = SplitIndex(a), kb = SplitIndex(b);
      return ka != kb ? ka < kb : a.filename() < b.filename();
    });
    if (files.empty()) {
      return NotFoundError(path + ": a folder without " + extension + " files (not a ROS 2 bag in " + storage +
                           " storage)");
    }
  }
  // Whole compressed files are decompressed into temporary files, opened, and removed at once
  // (the open files stay readable until the bag is closed).
  std::vector<fs::path> temporary;
  if (file_compressed) {
    for (fs::path& file : files) {
      StatusOr<fs::path> plain = DecompressFileToTemp(file);
      if (!plain.ok()) {
        for (const fs::path& t : temporary) fs::remove_all(t.parent_path(), ec);
        return plain.status();
      }
      temporary.push_back(*plain);
      file = *plain;
    }
  }
  StatusOr<std::unique_ptr<Ros2Storage>> storage = mcap ? OpenMcapStorage(files) : SqliteStorage::Open(files);
  for (const fs::path& t : temporary) fs::remove_all(t.parent_path(), ec);
  if (!storage.ok()) return storage.status();
  std::unique_ptr<Ros2Storage> opened = std::move(*storage);
  if (message_compressed) opened = DecompressingMessages(std::move(opened));
  return std::unique_ptr<rosbag_io::BagReader>(std::make_unique<Ros2Bag>(std::move(opened)));
}

}  // namespace mapserver::readers

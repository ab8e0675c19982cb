#include "tests/bench/frames_bench.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include <stdlib.h>

#include "client/replay_source.h"
#include "common/point_codec.h"
#include "mapserver/v1/ingest.pb.h"
#include "proto/convert.h"
#include "storage/rocksdb_storage.h"
#include "storage/scan_log.h"

namespace mapserver::bench {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

double Mean(const std::vector<double>& v) {
  double sum = 0.0;
  for (double x : v) sum += x;
  return v.empty() ? 0.0 : sum / static_cast<double>(v.size());
}

struct Variant {
  std::string name;
  PointEncoding encoding;
};

std::vector<Variant> Variants(const std::vector<int>& levels) {
  std::vector<Variant> out;
  const auto named = [](const std::string& name, int level, float step_m) {
    PointEncoding e = *PointEncodingOfName(name);
    e.zstd_level = level;
    e.point_step_m = step_m;
    return e;
  };
  out.push_back({"float32", named("float32", 1, 0.004f)});
  out.push_back({"int16", named("int16", 1, 0.004f)});
  for (const char* name : {"float32-zstd", "int16-zstd", "int16-delta-zstd"}) {
    for (int level : levels) out.push_back({std::string(name) + " level " + std::to_string(level), named(name, level, 0.004f)});
  }
  // The finest step the int16 records allow for each frame (1 mm asked, coarser where needed).
  out.push_back({"int16-delta-zstd level 1, 1 mm asked", named("int16-delta-zstd", 1, 0.001f)});
  return out;
}

// The ScanFrame as the client builds it (client/ingest_session.cc EncodeFrame), with `points`.
v1::ScanFrame FrameOf(const client::ReplayFrame& f, uint64_t seq, const EncodedPoints& points) {
  v1::ScanFrame out;
  out.set_seq(seq);
  out.set_timestamp_s(f.scan.timestamp_s);
  out.set_point_count(static_cast<uint32_t>(f.scan.points_sensor.size()));
  out.set_point_encoding(static_cast<v1::PointEncoding>(static_cast<int>(points.layout)));
  out.set_points_compression(static_cast<v1::PointCompression>(static_cast<int>(points.compression)));
  out.set_point_step_m(points.point_step_m);
  out.set_intensity_step(points.intensity_step);
  out.set_points(points.bytes);
  *out.mutable_t_odom_base() = proto::TransformToProto(f.T_odom_base);
  *out.mutable_t_base_sensor() = proto::TransformToProto(f.T_base_sensor);
  if (f.T_map_sensor) *out.mutable_t_map_sensor() = proto::TransformToProto(*f.T_map_sensor);
  if (f.gnss) {
    out.mutable_gnss()->set_lat_deg(f.gnss->position.lat_deg);
    out.mutable_gnss()->set_lon_deg(f.gnss->position.lon_deg);
    out.mutable_gnss()->set_alt_m(f.gnss->position.alt_m);
    out.mutable_gnss()->set_horizontal_stddev_m(f.gnss->horizontal_stddev_m);
  }
  out.set_sensor_id(f.scan.sensor_id);
  return out;
}

// Bytes on disk under `dir` (RocksDB's WAL and tables).
uintmax_t DiskBytes(const std::filesystem::path& dir) {
  uintmax_t total = 0;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(dir)) {
    if (entry.is_regular_file()) total += entry.file_size();
  }
  return total;
}

struct LogFigures {
  double record_bytes_per_frame = 0.0;  // as read back from the log
  double disk_bytes_per_frame = 0.0;    // the database folder after the appends, per frame
  double append_ms_median = 0.0;        // one synced append, waited for
};

// Appends `frames` to the RocksDB scan log (synced, as the server does) in a fresh folder, reads
// them back and measures the folder.
StatusOr<LogFigures> MeasureScanLog(const std::vector<std::string>& frames) {
  char pattern[] = "/tmp/mapbench-frames-XXXXXX";
  if (mkdtemp(pattern) == nullptr) return InternalError("mkdtemp failed");
  const std::filesystem::path dir = pattern;
  LogFigures out;
  {
    StatusOr<std::unique_ptr<storage::RocksDbStorage>> db = storage::RocksDbStorage::Open(dir.string());
    if (!db.ok()) return db.status();
    std::vector<double> ms;
    for (size_t i = 0; i < frames.size(); ++i) {
      const auto t0 = Clock::now();
      StatusOr<storage::AppendResult> r =
          storage::AppendAndWait((*db)->scan_log(), "bench", storage::FrameId{"robot", i + 1}, frames[i]);
      ms.push_back(MsSince(t0));
      if (!r.ok()) return r.status();
    }
    double bytes = 0.0;
    MAPSERVER_RETURN_IF_ERROR((*db)->scan_log().Replay("bench", 0, [&](const storage::LogRecord& record) {
      bytes += static_cast<double>(record.bytes.size());
      return true;
    }));
    out.record_bytes_per_frame = bytes / static_cast<double>(frames.size());
    out.append_ms_median = Median(ms);
  }
  out.disk_bytes_per_frame = static_cast<double>(DiskBytes(dir)) / static_cast<double>(frames.size());
  std::filesystem::remove_all(dir);
  return out;
}

}  // namespace

int RunFramesBench(const FramesBenchOptions& options, bool as_json) {
  const std::string folder = options.data_dir + "/kitti-tracking-0000";
  auto source = client::OpenReplaySource(folder, client::ReplayPoses::kProvided);
  if (!source.ok()) {
    std::fprintf(stderr, "mapbench frames: %s\n", source.status().ToString().c_str());
    return 1;
  }
  const size_t n = std::min<size_t>((*source)->size(), static_cast<size_t>(options.frames));
  std::vector<client::ReplayFrame> frames;
  size_t points_total = 0;
  for (size_t i = 0; i < n; ++i) {
    auto frame = (*source)->Read(i);
    if (!frame.ok()) {
      std::fprintf(stderr, "mapbench frames: %s\n", frame.status().ToString().c_str());
      return 1;
    }
    points_total += frame->scan.points_sensor.size();
    frames.push_back(std::move(*frame));
  }

  json results = json::array();
  double float32_frame_bytes = 0.0;
  for (const Variant& v : Variants(options.zstd_levels)) {
    std::vector<double> encode_ms, decode_ms;
    double points_bytes = 0.0, frame_bytes = 0.0, max_error_m = 0.0, max_intensity_error = 0.0;
    // The scan log of today's frames and of the client's default (appending costs a synced
    // write per frame: the others follow from scan_frame_bytes, which is what the log stores).
    const bool log_it = v.name == "float32" || v.name == std::string(kDefaultPointEncodingName) + " level 1";
    std::vector<std::string> serialized;
    for (size_t i = 0; i < frames.size(); ++i) {
      const std::vector<PointXYZI>& in = frames[i].scan.points_sensor;
      const auto t0 = Clock::now();
      StatusOr<EncodedPoints> encoded = EncodePoints(in, v.encoding);
      encode_ms.push_back(MsSince(t0));
      if (!encoded.ok()) {
        std::fprintf(stderr, "mapbench frames: %s: %s\n", v.name.c_str(), encoded.status().ToString().c_str());
        return 1;
      }
      const PointsView view{encoded->bytes, encoded->layout, encoded->compression, encoded->point_step_m,
                            encoded->intensity_step};
      const auto t1 = Clock::now();
      StatusOr<std::vector<PointXYZI>> decoded = DecodePoints(view, in.size());
      decode_ms.push_back(MsSince(t1));
      if (!decoded.ok()) {
        std::fprintf(stderr, "mapbench frames: %s: %s\n", v.name.c_str(), decoded.status().ToString().c_str());
        return 1;
      }
      for (size_t k = 0; k < in.size(); ++k) {
        const PointXYZI& a = in[k];
        const PointXYZI& b = (*decoded)[k];
        max_error_m = std::max({max_error_m, double{std::abs(a.x - b.x)}, double{std::abs(a.y - b.y)},
                                double{std::abs(a.z - b.z)}});
        max_intensity_error = std::max(max_intensity_error, double{std::abs(a.intensity - b.intensity)});
      }
      points_bytes += static_cast<double>(encoded->bytes.size());
      const v1::ScanFrame frame = FrameOf(frames[i], i + 1, *encoded);
      frame_bytes += static_cast<double>(frame.ByteSizeLong());
      if (log_it) serialized.push_back(frame.SerializeAsString());
    }
    const double frames_d = static_cast<double>(frames.size());
    if (v.name == "float32") float32_frame_bytes = frame_bytes / frames_d;
    json log = nullptr;
    if (log_it) {
      StatusOr<LogFigures> figures = MeasureScanLog(serialized);
      if (!figures.ok()) {
        std::fprintf(stderr, "mapbench frames: scan log: %s\n", figures.status().ToString().c_str());
        return 1;
      }
      log = {{"record_bytes_per_frame", figures->record_bytes_per_frame},
             {"disk_bytes_per_frame", figures->disk_bytes_per_frame},
             {"synced_append_ms_median", figures->append_ms_median}};
    }
    results.push_back({{"encoding", v.name},
                       {"scan_log", log},
                       {"points_bytes_per_frame", points_bytes / frames_d},
                       {"bytes_per_point", points_bytes / static_cast<double>(points_total)},
                       {"scan_frame_bytes_per_frame", frame_bytes / frames_d},
                       {"share_of_float32", float32_frame_bytes > 0 ? frame_bytes / frames_d / float32_frame_bytes : 1.0},
                       {"encode_ms_median", Median(encode_ms)},
                       {"encode_ms_mean", Mean(encode_ms)},
                       {"decode_ms_median", Median(decode_ms)},
                       {"decode_ms_mean", Mean(decode_ms)},
                       {"max_error_m", max_error_m},
                       {"max_intensity_error", max_intensity_error}});
  }
  const json out = {{"benchmark", "frames"},
                    {"data", "kitti-tracking-0000 (real HDL-64 scans, OXTS poses provided)"},
                    {"frames", frames.size()},
                    {"points_per_frame", static_cast<double>(points_total) / static_cast<double>(frames.size())},
                    {"threads", 1},
                    {"encodings", results}};
  if (as_json) {
    std::printf("%s\n", out.dump(2).c_str());
    return 0;
  }
  std::printf("%zu frames of kitti-tracking-0000, %.0f points per frame\n", frames.size(),
              out["points_per_frame"].get<double>());
  std::printf("%-38s %12s %8s %12s %7s %9s %9s %10s\n", "encoding", "points B", "B/point", "ScanFrame B", "share",
              "enc ms", "dec ms", "max err m");
  for (const json& r : results) {
    std::printf("%-38s %12.0f %8.2f %12.0f %7.3f %9.2f %9.2f %10.5f\n", r["encoding"].get<std::string>().c_str(),
                r["points_bytes_per_frame"].get<double>(), r["bytes_per_point"].get<double>(),
                r["scan_frame_bytes_per_frame"].get<double>(), r["share_of_float32"].get<double>(),
                r["encode_ms_median"].get<double>(), r["decode_ms_median"].get<double>(),
                r["max_error_m"].get<double>());
  }
  for (const json& r : results) {
    if (r["scan_log"].is_null()) continue;
    std::printf("scan log, %s: %.0f B per record, %.0f B on disk per frame, synced append %.2f ms\n",
                r["encoding"].get<std::string>().c_str(), r["scan_log"]["record_bytes_per_frame"].get<double>(),
                r["scan_log"]["disk_bytes_per_frame"].get<double>(),
                r["scan_log"]["synced_append_ms_median"].get<double>());
  }
  return 0;
}

}  // namespace mapserver::bench

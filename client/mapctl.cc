// mapctl: command line client of the map server, on top of MapClient and IngestSession.
//
// Exit codes: 0 success (for `health`: the service is SERVING), 1 the server answered
// otherwise or could not be reached, 2 bad command line, 3 the server rejected a replayed frame.

// GCC 12 reports a false "potential null pointer dereference" inside libstdc++ code inlined into
// CLI11 (CLI::detail::split); silence it for the CLI11 header only, our code stays checked.
// It must stay the first include, so that the libstdc++ headers it pulls in are covered too.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnull-dereference"
#include <CLI/CLI.hpp>
#pragma GCC diagnostic pop

#include <algorithm>
#include <chrono>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "client/ingest_session.h"
#include "common/point_codec.h"
#include "client/map_client.h"
#include "client/mapctl_output.h"
#include "edge/robot_estimator.h"
#include "edge/lidar_odometry_source.h"
#include "client/replay_source.h"

namespace {

using mapserver::Status;
using mapserver::StatusOr;

constexpr int kExitFailure = 1;
constexpr int kExitUsage = 2;
constexpr int kExitRejected = 3;

struct GlobalOptions {
  std::string server = "127.0.0.1:50051";
  std::string token;
  std::string token_file;
  std::string tls_ca;
  bool tls = false;
  double timeout_s = 10.0;
};

// The whole of a small text file, trailing whitespace removed; NOT_FOUND naming `option`.
StatusOr<std::string> ReadSmallFile(const std::string& option, const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) return mapserver::NotFoundError(option + ": cannot read " + path);
  std::ostringstream text;
  text << file.rdbuf();
  std::string content = text.str();
  while (!content.empty() && std::isspace(static_cast<unsigned char>(content.back()))) content.pop_back();
  return content;
}

StatusOr<mapserver::client::MapClient> Connect(const GlobalOptions& global) {
  mapserver::client::ClientOptions options;
  options.token = global.token;
  if (options.token.empty() && !global.token_file.empty()) {
    auto token = ReadSmallFile("--token-file", global.token_file);
    if (!token.ok()) return token.status();
    options.token = *token;
  }
  options.tls = global.tls || !global.tls_ca.empty();
  if (!global.tls_ca.empty()) {
    auto pem = ReadSmallFile("--tls-ca", global.tls_ca);
    if (!pem.ok()) return pem.status();
    options.tls_root_certs_pem = *pem + "\n";
  }
  options.timeout_s = global.timeout_s;
  return mapserver::client::MapClient::Connect(global.server, options);
}

int Fail(const char* command, const Status& status) {
  std::fprintf(stderr, "mapctl %s: %s\n", command, status.ToString().c_str());
  return kExitFailure;
}

void PrintJson(const nlohmann::json& json) { std::printf("%s\n", json.dump(2).c_str()); }

// "a,b,c" into exactly `count` finite numbers; nullopt otherwise.
std::optional<std::vector<double>> ParseNumberList(const std::string& text, size_t count) {
  std::vector<double> values;
  size_t pos = 0;
  while (pos <= text.size()) {
    const size_t comma = std::min(text.find(',', pos), text.size());
    const std::string token = text.substr(pos, comma - pos);
    char* end = nullptr;
    const double value = std::strtod(token.c_str(), &end);
    if (token.empty() || *end != '\0' || !std::isfinite(value)) return std::nullopt;
    values.push_back(value);
    pos = comma + 1;
  }
  if (values.size() != count) return std::nullopt;
  return values;
}

// A CLI11 check for `count` comma-separated numbers whose first half is <= the second half
// (a box min,...,max,...), naming the expected form in its message.
CLI::Validator NumberListCheck(size_t count, const std::string& form, bool min_max) {
  return CLI::Validator(
      [count, form, min_max](const std::string& text) -> std::string {
        const auto values = ParseNumberList(text, count);
        if (!values) {
          return "expected " + std::to_string(count) + " comma-separated numbers " + form +
                 ", got '" + text + "'";
        }
        if (min_max) {
          for (size_t i = 0; i < count / 2; ++i) {
            if ((*values)[i] > (*values)[i + count / 2]) {
              return "min must not exceed max on axis " + std::to_string(i) + " in '" + text + "'";
            }
          }
        }
        return "";
      },
      form);
}

// ---- health ----

int RunHealth(const GlobalOptions& global, const std::string& service) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("health", client.status());
  const auto state = client->Health(service);
  if (!state.ok()) return Fail("health", state.status());
  std::printf("%s\n", std::string(mapserver::client::HealthStateName(*state)).c_str());
  return *state == mapserver::client::HealthState::kServing ? 0 : kExitFailure;
}

// ---- replay ----

struct ReplayArgs {
  std::string source;
  std::string robot_id;
  std::string map_id;
  std::string poses = "auto";
  double rate = 0.0;
  size_t first = 0;
  size_t count = std::numeric_limits<size_t>::max();
  bool resume = false;
  uint32_t window = 8;
  // IngestOptions::reconnect_total_s: long enough to outlast server restarts (~6 s) and short
  // outages; a robot that has to wait longer keeps its frames and runs the replay again.
  double reconnect_for_s = 300.0;
  std::optional<int> max_reconnects;
  bool quiet = false;
  // Estimation on the robot (edge/robot_estimator.h).
  bool estimate_on_client = false;
  std::string client_estimator = "cnn";
  // The robot's sensor for that estimation, as the server's dynamics.range_image says it.
  mapserver::dynamics::RangeImageConfig sensor_image;
  // IngestOptions::point_encoding by name (common/point_codec.h PointEncodingNames()).
  std::string point_encoding{mapserver::kDefaultPointEncodingName};
  // Print what the source holds and what a replay would send; contact no server.
  bool dry_run = false;
  // Odometry from the scans (client/lidar_odometry_source.h).
  bool lidar_odometry = false;
  // ROS 1 and ROS 2 bags: topics and frames (empty: found by type).
  mapserver::client::RosBagInputs bag;
};

// A one-line progress bar on stderr, redrawn at most every 0.1 s (and at the end).
class ProgressBar {
 public:
  explicit ProgressBar(bool enabled) : enabled_(enabled) {}

  void Update(const mapserver::client::IngestProgress& progress, size_t total, bool final_update) {
    if (!enabled_) return;
    const auto now = std::chrono::steady_clock::now();
    if (!final_update && now - last_draw_ < std::chrono::milliseconds(100)) return;
    last_draw_ = now;
    const uint64_t done = progress.frames_acked + progress.frames_skipped;
    const double elapsed_s = std::chrono::duration<double>(now - start_).count();
    const double points_per_s =
        elapsed_s > 0.0 ? static_cast<double>(progress.points_acked) / elapsed_s : 0.0;
    constexpr int kWidth = 30;
    const int filled =
        total == 0 ? kWidth
                   : static_cast<int>(static_cast<double>(kWidth) * static_cast<double>(done) /
                                      static_cast<double>(total));
    std::string bar(static_cast<size_t>(std::clamp(filled, 0, kWidth)), '#');
    bar.resize(kWidth, '.');
    std::fprintf(stderr, "\rreplay [%s] %llu/%zu frames acked, %.2f Mpoints/s, %llu reconnects",
                 bar.c_str(), static_cast<unsigned long long>(done), total, points_per_s / 1e6,
                 static_cast<unsigned long long>(progress.reconnects));
    if (final_update) std::fprintf(stderr, "\n");
  }

 private:
  bool enabled_;
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
  std::chrono::steady_clock::time_point last_draw_{};
};

mapserver::client::ReplayPoses ParsePoses(const std::string& text) {
  if (text == "provided") return mapserver::client::ReplayPoses::kProvided;
  if (text == "odometry") return mapserver::client::ReplayPoses::kOdometry;
  return mapserver::client::ReplayPoses::kAuto;
}

const char* PoseFrameName(mapserver::client::ReplayPoseFrame frame) {
  switch (frame) {
    case mapserver::client::ReplayPoseFrame::kMapEnu:
      return "provided, converted from GNSS/INS into the map's ENU frame";
    case mapserver::client::ReplayPoseFrame::kSourceFrame:
      return "provided, in the source's own frame (not ENU: no GNSS)";
    case mapserver::client::ReplayPoseFrame::kNone:
      break;
  }
  return "none sent: odometry and calibration only, the server localizes";
}

// `mapctl replay --dry-run`: what the source holds (its first and last frames read in full) and
// what a replay with these options would send. Exit 0 when every selected frame's ends read.
int RunReplayDryRun(const mapserver::client::ReplaySource& source, const ReplayArgs& args) {
  const size_t last = std::min(source.size() - 1, args.first + std::min(args.count, source.size() - args.first) - 1);
  auto first_frame = source.Read(args.first);
  if (!first_frame.ok()) return Fail("replay --dry-run", first_frame.status());
  auto last_frame = source.Read(last);
  if (!last_frame.ok()) return Fail("replay --dry-run", last_frame.status());
  std::printf("source: %s\n", source.Describe().c_str());
  std::printf("frames: %zu in the source; would send positions %zu..%zu (%zu frames)\n", source.size(), args.first,
              last, last - args.first + 1);
  const double t0 = first_frame->scan.timestamp_s, t1 = last_frame->scan.timestamp_s;
  std::printf("time: %.3f .. %.3f s (%.1f s)\n", t0, t1, t1 - t0);
  std::printf("points: %zu in the first frame, %zu in the last; rings: %s\n", first_frame->scan.points_sensor.size(),
              last_frame->scan.points_sensor.size(), first_frame->scan.has_ring() ? "yes" : "no");
  std::printf("poses (--poses %s): %s\n", args.poses.c_str(), PoseFrameName(source.pose_frame()));
  if (args.lidar_odometry) std::printf("odometry: from the scans (--lidar-odometry), computed while sending\n");
  if (const std::optional<mapserver::client::Geodetic> fix = source.FixOf(args.first)) {
    std::printf("gnss: yes, first fix %.7f, %.7f, %.2f m\n", fix->lat_deg, fix->lon_deg, fix->alt_m);
  } else {
    std::printf("gnss: no\n");
  }
  const Eigen::Vector3d t = first_frame->T_base_sensor.translation();
  std::printf("calibration: sensor on the base at (%.3f, %.3f, %.3f) m%s\n", t.x(), t.y(), t.z(),
              first_frame->T_base_sensor.isApprox(mapserver::Transform3d::Identity()) ? " (identity: base = sensor)"
                                                                                     : "");
  std::vector<std::string> missing;
  if (source.pose_frame() == mapserver::client::ReplayPoseFrame::kNone) missing.push_back("ground-truth poses");
  if (!source.FixOf(args.first)) missing.push_back("GNSS fixes (no georeference: the map stays in the source's frame)");
  if (!first_frame->scan.has_ring()) missing.push_back("laser rings (rows come from the elevation)");
  std::printf("missing: %s\n", missing.empty() ? "nothing" : "");
  for (const std::string& m : missing) std::printf("  - %s\n", m.c_str());
  return 0;
}

int RunReplay(const GlobalOptions& global, const ReplayArgs& args) {
  mapserver::client::ReplaySourceOptions source_options;
  source_options.poses = ParsePoses(args.poses);
  source_options.bag = args.bag;
  auto source = mapserver::client::OpenReplaySource(args.source, source_options);
  if (!source.ok()) {
    std::fprintf(stderr, "mapctl replay: %s\n", source.status().ToString().c_str());
    // A folder that is no source, or poses it cannot give, is a command-line mistake.
    const mapserver::StatusCode code = source.status().code();
    return code == mapserver::StatusCode::kInvalidArgument ||
                   code == mapserver::StatusCode::kNotFound
               ? kExitUsage
               : kExitFailure;
  }
  if (args.first >= (*source)->size()) {
    std::fprintf(stderr, "mapctl replay: --first %zu: the source has only %zu frames\n",
                 args.first, (*source)->size());
    return kExitUsage;
  }
  if (args.dry_run) return RunReplayDryRun(**source, args);
  if (args.lidar_odometry) *source = mapserver::edge::WithLidarOdometry(std::move(*source));
  if (args.robot_id.empty() || args.map_id.empty()) {
    std::fprintf(stderr, "mapctl replay: --robot and --map are required (except with --dry-run)\n");
    return kExitUsage;
  }
  auto client = Connect(global);
  if (!client.ok()) return Fail("replay", client.status());
  mapserver::client::IngestOptions options;
  options.robot_id = args.robot_id;
  options.map_id = args.map_id;
  options.resume = args.resume;
  options.max_in_flight = args.window;
  options.reconnect_total_s = args.reconnect_for_s;
  options.max_reconnects = args.max_reconnects;
  // The CLI checks the name against PointEncodingNames().
  options.point_encoding = *mapserver::PointEncodingOfName(args.point_encoding);
  if (args.estimate_on_client) {
    auto estimate = mapserver::edge::MakeRobotEstimator({args.client_estimator, "", args.sensor_image});
    if (!estimate.ok()) return Fail("replay", estimate.status());
    options.estimate = std::move(*estimate);
  }
  auto session = mapserver::client::IngestSession::Open(*client, options);
  if (!session.ok()) return Fail("replay", session.status());
  if (!args.quiet) {
    std::fprintf(stderr, "mapctl replay: %s; server has seq <= %llu durable\n",
                 (*source)->Describe().c_str(),
                 static_cast<unsigned long long>((*session)->last_durable_seq_at_open()));
  }

  mapserver::client::ReplayOptions replay;
  replay.first = args.first;
  replay.count = args.count;
  replay.rate = args.rate;
  replay.continue_sequence = args.resume;
  // Which frame the poses go in is part of the result (a map built in another frame than the
  // API's ENU one does not line up with roads or lat/lon), so it is printed even with --quiet.
  auto map_frame = mapserver::client::ChooseReplayMapFrame(**source, **session, replay);
  if (!map_frame.ok()) return Fail("replay", map_frame.status());
  std::printf("source: %s\n", (*source)->Describe().c_str());
  std::printf("map frame: %s\n", map_frame->description.c_str());
  std::fflush(stdout);

  ProgressBar bar(!args.quiet);
  replay.on_progress = [&bar](const mapserver::client::IngestProgress& progress, size_t total) {
    bar.Update(progress, total, false);
  };
  const size_t selected = std::min(args.count, (*source)->size() - args.first);
  auto result = mapserver::client::Replay(**source, session->get(), replay);
  const mapserver::client::IngestProgress progress = (*session)->progress();
  bar.Update(progress, selected, true);
  if (!result.ok()) {
    Fail("replay", result.status());
    return result.status().code() == mapserver::StatusCode::kFailedPrecondition &&
                   progress.frames_rejected > 0
               ? kExitRejected
               : kExitFailure;
  }
  std::printf("frames %zu acked %llu skipped %llu duplicate %llu rejected %llu reconnects %llu\n",
              result->frames_total, static_cast<unsigned long long>(progress.frames_acked),
              static_cast<unsigned long long>(progress.frames_skipped),
              static_cast<unsigned long long>(progress.frames_duplicate),
              static_cast<unsigned long long>(progress.frames_rejected),
              static_cast<unsigned long long>(progress.reconnects));
  return 0;
}

// ---- queries ----

int RunPose(const GlobalOptions& global, const std::string& robot_id,
            std::optional<double> timestamp_s) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("pose", client.status());
  auto pose = client->GetPose(robot_id, timestamp_s);
  if (!pose.ok()) return Fail("pose", pose.status());
  PrintJson(mapserver::client::mapctl::ToJson(*pose));
  return 0;
}

struct RegionArgs {
  std::string map_id;
  std::string box;
  uint32_t lod = 0;
  float min_reflectance = 0.f;
  uint32_t max_cells = 0;
  bool json = false;
  std::string ply;
};

int RunRegion(const GlobalOptions& global, const RegionArgs& args) {
  const std::vector<double> b = *ParseNumberList(args.box, 6);  // checked by the parser
  mapserver::client::RegionQuery query;
  query.map_id = args.map_id;
  query.box_map = {b[0], b[1], b[2], b[3], b[4], b[5]};
  query.lod = args.lod;
  query.min_reflectance = args.min_reflectance;
  query.max_cells = args.max_cells;
  auto client = Connect(global);
  if (!client.ok()) return Fail("region", client.status());
  // 0: every cell of the box, page by page (each answer is bounded by the server's limit).
  auto region = args.max_cells == 0 ? client->GetWholeRegion(query) : client->GetRegion(query);
  if (!region.ok()) return Fail("region", region.status());
  if (!args.ply.empty()) {
    const Status written = mapserver::client::mapctl::WriteRegionPly(*region, args.ply);
    if (!written.ok()) return Fail("region", written);
  }
  if (args.json) {
    PrintJson(mapserver::client::mapctl::ToJson(*region));
  } else {
    std::printf("cells %zu cell_size_m %g map_version %llu truncated %s\n", region->cells.size(),
                region->cell_size_m, static_cast<unsigned long long>(region->map_version),
                region->truncated ? "true" : "false");
  }
  return 0;
}

struct CostmapArgs {
  std::string map_id;
  std::string box;
  std::string z = "-1000,1000";
  double resolution_m = 0.0;
  std::string out;
  bool json = false;
};

int RunCostmap(const GlobalOptions& global, const CostmapArgs& args) {
  if (args.out.empty() && !args.json) {
    std::fprintf(stderr, "mapctl costmap: give --out FILE.pgm|FILE.png or --json\n");
    return kExitUsage;
  }
  if (!args.out.empty() && !args.out.ends_with(".pgm") && !args.out.ends_with(".png")) {
    std::fprintf(stderr, "mapctl costmap: --out %s: expected a .pgm or .png file name\n",
                 args.out.c_str());
    return kExitUsage;
  }
  const std::vector<double> b = *ParseNumberList(args.box, 4);
  const std::vector<double> z = *ParseNumberList(args.z, 2);
  mapserver::client::CostmapQuery query;
  query.map_id = args.map_id;
  query.min_x_m = b[0];
  query.min_y_m = b[1];
  query.max_x_m = b[2];
  query.max_y_m = b[3];
  query.z_min_m = z[0];
  query.z_max_m = z[1];
  query.resolution_m = args.resolution_m;
  auto client = Connect(global);
  if (!client.ok()) return Fail("costmap", client.status());
  auto costmap = client->GetCostmap(query);
  if (!costmap.ok()) return Fail("costmap", costmap.status());
  if (!args.out.empty()) {
    const Status written = mapserver::client::mapctl::WriteCostmapImage(*costmap, args.out);
    if (!written.ok()) return Fail("costmap", written);
  }
  if (args.json) PrintJson(mapserver::client::mapctl::ToJson(*costmap));
  return 0;
}

int RunExport(const GlobalOptions& global, const std::string& map_id, const std::string& format,
              const std::string& out) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("export", client.status());
  auto result = client->ExportMap(map_id, *mapserver::client::ParseExportFormat(format), out);
  if (!result.ok()) return Fail("export", result.status());
  std::printf("wrote %llu bytes (map_version %llu) to %s\n",
              static_cast<unsigned long long>(result->bytes_written),
              static_cast<unsigned long long>(result->map_version), out.c_str());
  return 0;
}

// ---- maps and robots ----

struct MapsArgs {
  std::string map_id;
  std::string origin;  // "": none (the map takes the first GNSS fix)
  double voxel_size_m = 0.0;
  double max_range_m = 0.0;
  std::string osm_path;
  std::string ray_tracing;
  std::string road_layer;
};

int RunMapsList(const GlobalOptions& global) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("maps list", client.status());
  auto maps = client->ListMaps();
  if (!maps.ok()) return Fail("maps list", maps.status());
  nlohmann::json out = nlohmann::json::array();
  for (const mapserver::client::MapInfo& info : *maps) out.push_back(mapserver::client::mapctl::ToJson(info));
  PrintJson(out);
  return 0;
}

int RunMapsCreate(const GlobalOptions& global, const MapsArgs& args) {
  mapserver::client::MapSpec spec;
  spec.map_id = args.map_id;
  if (!args.origin.empty()) {
    const std::vector<double> origin = *ParseNumberList(args.origin, 3);  // checked by the parser
    spec.origin = mapserver::client::Geodetic{origin[0], origin[1], origin[2]};
  }
  spec.voxel_size_m = args.voxel_size_m;
  spec.max_range_m = args.max_range_m;
  spec.osm_path = args.osm_path;
  spec.ray_tracing = args.ray_tracing;
  spec.road_layer = args.road_layer;
  auto client = Connect(global);
  if (!client.ok()) return Fail("maps create", client.status());
  auto info = client->CreateMap(spec);
  if (!info.ok()) return Fail("maps create", info.status());
  PrintJson(mapserver::client::mapctl::ToJson(*info));
  return 0;
}

int RunMapsDelete(const GlobalOptions& global, const std::string& map_id) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("maps delete", client.status());
  const Status deleted = client->DeleteMap(map_id);
  if (!deleted.ok()) return Fail("maps delete", deleted);
  std::printf("deleted %s\n", map_id.c_str());
  return 0;
}

int RunRobotsList(const GlobalOptions& global, const std::string& map_id) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("robots list", client.status());
  auto robots = client->ListRobots(map_id);
  if (!robots.ok()) return Fail("robots list", robots.status());
  nlohmann::json out = nlohmann::json::array();
  for (const mapserver::client::RobotInfo& info : *robots) out.push_back(mapserver::client::mapctl::ToJson(info));
  PrintJson(out);
  return 0;
}

int RunRobotsRegister(const GlobalOptions& global, const std::string& robot_id,
                      const std::string& map_id, const std::string& role) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("robots register", client.status());
  auto token = client->RegisterRobot(robot_id, map_id, *mapserver::client::ParseRobotRole(role));
  if (!token.ok()) return Fail("robots register", token.status());
  std::printf("%s\n", token->c_str());
  return 0;
}

int RunRobotsRotate(const GlobalOptions& global, const std::string& robot_id, const std::string& map_id) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("robots rotate", client.status());
  auto token = client->RotateRobotToken(robot_id, map_id);
  if (!token.ok()) return Fail("robots rotate", token.status());
  std::printf("%s\n", token->c_str());
  return 0;
}

int RunRobotsRevoke(const GlobalOptions& global, const std::string& robot_id, const std::string& map_id) {
  auto client = Connect(global);
  if (!client.ok()) return Fail("robots revoke", client.status());
  const Status revoked = client->RevokeRobot(robot_id, map_id);
  if (!revoked.ok()) return Fail("robots revoke", revoked);
  std::printf("revoked %s\n", robot_id.c_str());
  return 0;
}

// ---- command line ----

void AddGlobalOptions(CLI::App* app, GlobalOptions* global) {
  app->add_option("--server", global->server, "Server gRPC address host:port")
      ->type_name("HOST:PORT")
      ->capture_default_str();
  app->add_option("--token", global->token,
                  "Bearer token sent with every call (from AdminService.RegisterRobot); also "
                  "read from $MAPSERVER_TOKEN, which keeps it out of the process list")
      ->type_name("TOKEN")
      ->envname("MAPSERVER_TOKEN");
  app->add_option("--token-file", global->token_file,
                  "File holding the bearer token (e.g. the server's <data_dir>/admin.token); used "
                  "when --token and $MAPSERVER_TOKEN are not given")
      ->type_name("PATH");
  app->add_flag("--tls", global->tls, "Connect with TLS, verifying the server against the system's roots");
  app->add_option("--tls-ca", global->tls_ca, "Connect with TLS, verifying the server against this PEM CA file")
      ->type_name("PATH");
  app->add_option("--timeout-s", global->timeout_s, "Deadline of each call in seconds")
      ->type_name("SECONDS")
      ->check(
          [](const std::string& text) -> std::string {
            char* end = nullptr;
            const double value = std::strtod(text.c_str(), &end);
            if (end == text.c_str() || *end != '\0' || !(value > 0.0) || !std::isfinite(value)) {
              return "expected a positive number of seconds, got " + text;
            }
            return "";
          },
          "POSITIVE")
      ->capture_default_str();
}

CLI::App* AddReplay(CLI::App* app, ReplayArgs* args) {
  CLI::App* replay = app->add_subcommand(
      "replay",
      "Stream a recorded sequence to the server: a KITTI tracking folder (pcd/ + oxts*/), a KITTI "
      "raw drive (velodyne_points/data/*.bin + oxts/ + calib_imu_to_velo.txt), a "
      "KITTI odometry folder (velodyne/*.bin + poses.txt + calib.txt), a folder of .pcd[.xz] "
      "(+ poses.txt or poses.csv), a ROS 1 bag or a ROS 2 bag (folder, .db3 or .mcap; PointCloud2 + "
      "Odometry or /tf, /tf_static, NavSatFix + Imu)");
  replay->add_option("source", args->source, "The sequence folder, .bag file, ROS 2 bag folder, .db3 or .mcap file")
      ->required()
      ->check(CLI::ExistingPath);
  replay->add_flag("--lidar-odometry", args->lidar_odometry,
                   "Send odometry computed from the scans (scan-to-local-map ICP) instead of the source's: "
                   "for folders without usable odometry");
  replay->add_option("--cloud-topic", args->bag.cloud_topic,
                     "ROS bag: the sensor_msgs/PointCloud2 topic (default: the bag's only one)");
  replay->add_option("--odom-topic", args->bag.odometry_topic,
                     "ROS bag: the nav_msgs/Odometry topic (default: the bag's only one, else /tf into "
                     "the base frame)");
  replay->add_option("--fix-topic", args->bag.fix_topic,
                     "ROS bag: the sensor_msgs/NavSatFix topic (default: the bag's only one)");
  replay->add_option("--imu-topic", args->bag.imu_topic,
                     "ROS bag: the sensor_msgs/Imu topic whose orientation, with the fixes, gives poses "
                     "in the map's ENU frame (default: the bag's only one)");
  replay->add_option("--base-frame", args->bag.base_frame,
                     "ROS bag: the robot's base frame (default: the odometry's child frame, else the "
                     "cloud's frame)");
  replay
      ->add_option("--sync-tolerance", args->bag.sync_tolerance_s,
                   "ROS bag: most seconds between a cloud's stamp and the odometry, fix and IMU "
                   "messages used with it; clouds without them are left out")
      ->check(CLI::Range(0.0, 10.0))
      ->capture_default_str();
  replay->add_option("--robot", args->robot_id, "Robot id (as registered; required unless --dry-run)");
  replay->add_option("--map", args->map_id, "Map id (required unless --dry-run)");
  replay->add_flag("--dry-run", args->dry_run,
                   "Print what the source holds (frames, time span, poses, GNSS, calibration, rings) and what "
                   "is missing, and send nothing");
  replay
      ->add_option("--poses", args->poses,
                   "provided: send the source's ground-truth poses as t_map_sensor; odometry: "
                   "odometry and calibration only; auto: provided when the source has poses")
      ->check(CLI::IsMember({"auto", "provided", "odometry"}))
      ->capture_default_str();
  replay
      ->add_option("--rate", args->rate,
                   "Real-time factor (1 = recorded speed); 0 sends as fast as the server acks")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  replay->add_option("--first", args->first, "Position of the first frame to send (0-based)")
      ->check(CLI::NonNegativeNumber);
  replay->add_option("--count", args->count, "Number of frames to send (default: all)")
      ->check(CLI::PositiveNumber);
  replay->add_flag("--resume", args->resume,
                   "Continue an earlier replay of this source: frame i has seq i + 1, frames the "
                   "server already has are skipped. Without it the replay is a new trajectory "
                   "whose seqs follow the robot's last durable one");
  replay->add_option("--window", args->window, "Most frames in flight (unacknowledged)")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  replay
      ->add_option("--reconnect-for", args->reconnect_for_s,
                   "When the stream breaks (e.g. the server restarts), keep reconnecting for this "
                   "many seconds, waiting 0.2 s and then twice as long each time up to 10 s; the "
                   "frames not yet acknowledged are kept and resent. 0 disables reconnecting")
      ->type_name("SECONDS")
      ->check(CLI::Range(0.0, 1e6))
      ->capture_default_str();
  replay
      ->add_option("--max-reconnects", args->max_reconnects,
                   "Also stop after this many reconnect attempts per break (0 disables "
                   "reconnecting); default: no cap, --reconnect-for bounds them")
      ->check(CLI::Range(0, 1000000));
  replay
      ->add_option("--point-encoding", args->point_encoding,
                   "How the points go on the wire (and into the server's scan log): float32 sends "
                   "them exactly (16 bytes per point); int16* rounds x, y, z to 4 mm (coarser for "
                   "a frame with points beyond 131 m) and the intensity to 1/65535 of the frame's "
                   "largest (8 bytes per point); -zstd compresses (level 1); int16-delta-zstd "
                   "also codes each point as its difference to the one before")
      ->check(CLI::IsMember(mapserver::PointEncodingNames()))
      ->capture_default_str();
  replay->add_flag("--quiet", args->quiet, "No progress bar on stderr");
  replay->add_flag("--estimate-on-client", args->estimate_on_client,
                   "Estimate each frame's dynamic probabilities here (the committed models) and send "
                   "them; the server then skips its own estimator");
  replay->add_option("--client-estimator", args->client_estimator,
                     "The estimator of --estimate-on-client (dynamics.estimator names)")
      ->capture_default_str();
  // The sensor's range image for --estimate-on-client (the server's dynamics.range_image): a
  // 32- or 16-row one takes the per-sensor CNN.
  replay->add_option("--range-image-rows", args->sensor_image.height,
                     "Rows (beams) of the sensor's range image for --estimate-on-client")
      ->check(CLI::Range(1, 4096))
      ->capture_default_str();
  replay->add_option("--range-image-columns", args->sensor_image.width,
                     "Columns (points per revolution) of the sensor's range image for --estimate-on-client")
      ->check(CLI::Range(8, 65536))
      ->capture_default_str();
  replay->add_option("--range-image-fov-up", args->sensor_image.fov_up_deg,
                     "Upper edge of the sensor's vertical field of view [deg] for --estimate-on-client")
      ->check(CLI::Range(-90.0, 90.0))
      ->capture_default_str();
  replay->add_option("--range-image-fov-down", args->sensor_image.fov_down_deg,
                     "Lower edge of the sensor's vertical field of view [deg] for --estimate-on-client")
      ->check(CLI::Range(-90.0, 90.0))
      ->capture_default_str();
  replay->add_option("--range-image-rows-from", args->sensor_image.rows,
                     "A point's row for --estimate-on-client: elevation, ring_top_first or ring_bottom_first")
      ->check(CLI::IsMember({mapserver::dynamics::kRowsFromElevation, mapserver::dynamics::kRowsFromRingTopFirst,
                             mapserver::dynamics::kRowsFromRingBottomFirst}))
      ->capture_default_str();
  return replay;
}

int Run(int argc, char** argv) {
  CLI::App app{"mapctl: command line client of the fleet map server (gRPC)."};
  app.footer(
      "Exit codes: 0 success, 1 the server answered otherwise or could not be reached, "
      "2 bad command line, 3 the server rejected a replayed frame.");
  app.require_subcommand(1);
  // Global options are accepted before and after the subcommand.
  app.fallthrough();
  GlobalOptions global;
  AddGlobalOptions(&app, &global);

  std::string service;
  CLI::App* health = app.add_subcommand(
      "health",
      "Ask the server's grpc.health.v1 service; prints SERVING, NOT_SERVING, SERVICE_UNKNOWN "
      "or UNKNOWN and exits 0 only for SERVING");
  health
      ->add_option("--service", service,
                   "Fully qualified service to ask about, e.g. mapserver.v1.IngestService; "
                   "empty (the default) asks about the server as a whole")
      ->type_name("NAME");

  ReplayArgs replay_args;
  CLI::App* replay = AddReplay(&app, &replay_args);

  std::string pose_robot;
  std::optional<double> pose_time_s;
  CLI::App* pose = app.add_subcommand("pose", "Print a robot's pose in the map frame as JSON");
  pose->add_option("--robot", pose_robot, "Robot id")->required();
  pose->add_option("--time", pose_time_s, "Time stamp [s]; default: the latest pose");

  RegionArgs region_args;
  CLI::App* region = app.add_subcommand("region", "Read the cells of a box of a map");
  region->add_option("--map", region_args.map_id, "Map id")->required();
  region->add_option("--box", region_args.box, "Box in the map frame [m]")
      ->required()
      ->check(NumberListCheck(6, "minx,miny,minz,maxx,maxy,maxz", true));
  region->add_option("--lod", region_args.lod, "Level of detail (0 = full resolution)")
      ->check(CLI::Range(0, 8));
  region->add_option("--min-reflectance", region_args.min_reflectance, "Only cells at least this")
      ->check(CLI::Range(0.0, 1.0));
  region->add_option("--max-cells", region_args.max_cells,
                    "At most this many cells, in one answer (0: every cell, fetched page by page)");
  region->add_flag("--json", region_args.json, "Print the cells as JSON on stdout");
  region->add_option("--ply", region_args.ply, "Write the cells as binary PLY")->type_name("FILE");

  CostmapArgs costmap_args;
  CLI::App* costmap = app.add_subcommand("costmap", "Read a 2D occupancy grid of a map");
  costmap->add_option("--map", costmap_args.map_id, "Map id")->required();
  costmap->add_option("--box", costmap_args.box, "Rectangle in the map frame [m]")
      ->required()
      ->check(NumberListCheck(4, "minx,miny,maxx,maxy", true));
  costmap->add_option("--z", costmap_args.z, "Height band of the counted cells [m]")
      ->check(NumberListCheck(2, "zmin,zmax", true))
      ->capture_default_str();
  costmap->add_option("--resolution-m", costmap_args.resolution_m, "Cell size (0: the map's)")
      ->check(CLI::NonNegativeNumber);
  costmap->add_option("--out", costmap_args.out, "Write a .pgm or .png image")->type_name("FILE");
  costmap->add_flag("--json", costmap_args.json, "Print the grid as JSON on stdout");

  std::string export_map, export_format, export_out;
  CLI::App* export_cmd = app.add_subcommand("export", "Export a whole map to a file");
  export_cmd->add_option("--map", export_map, "Map id")->required();
  export_cmd->add_option("--format", export_format, "bt, ot (OctoMap) or ply")
      ->required()
      ->check(CLI::IsMember({"bt", "ot", "ply"}));
  export_cmd->add_option("--out", export_out, "Output file")->required();

  MapsArgs maps_args;
  CLI::App* maps = app.add_subcommand("maps", "List, create or delete maps");
  maps->require_subcommand(1);
  maps->fallthrough();
  CLI::App* maps_list = maps->add_subcommand("list", "Print every map as JSON");
  CLI::App* maps_create = maps->add_subcommand("create", "Create an empty map");
  maps_create->add_option("map_id", maps_args.map_id, "New map id")->required();
  maps_create->add_option("--origin", maps_args.origin,
                          "Geodetic origin lat_deg,lon_deg,alt_m of the map's ENU frame (default: none, the map "
                          "takes the first GNSS fix a robot sends; required with --osm)")
      ->check(NumberListCheck(3, "lat_deg,lon_deg,alt_m", false));
  maps_create->add_option("--voxel-size-m", maps_args.voxel_size_m, "Cell size (0: default)")
      ->check(CLI::NonNegativeNumber);
  maps_create->add_option("--max-range-m", maps_args.max_range_m, "Range clip (0: default)")
      ->check(CLI::NonNegativeNumber);
  maps_create->add_option("--osm", maps_args.osm_path, "OSM road network file on the server");
  maps_create->add_option("--ray-tracing", maps_args.ray_tracing,
                          "every_ray or end_cell (default: the server's maps.ray_tracing)")
      ->check(CLI::IsMember({"every_ray", "end_cell"}));
  maps_create->add_option("--road-layer", maps_args.road_layer,
                          "Roads the localizer weighs scans against: vehicle (default), foot (sidewalk "
                          "robots) or both; needs --osm")
      ->check(CLI::IsMember({"vehicle", "foot", "both"}));
  std::string delete_id;
  CLI::App* maps_delete = maps->add_subcommand("delete", "Delete a map and all its data");
  maps_delete->add_option("map_id", delete_id, "Map id")->required();

  std::string robots_map, register_robot, register_map, register_role = "mapper";
  CLI::App* robots = app.add_subcommand("robots", "List, register, rotate the token of, or revoke robots");
  robots->require_subcommand(1);
  robots->fallthrough();
  CLI::App* robots_list = robots->add_subcommand("list", "Print robots as JSON");
  robots_list->add_option("--map", robots_map, "Only robots of this map");
  CLI::App* robots_register =
      robots->add_subcommand("register", "Register a robot for a map; prints its token");
  robots_register->add_option("robot_id", register_robot, "Robot id")->required();
  robots_register->add_option("--map", register_map, "Map id")->required();
  robots_register->add_option("--role", register_role, "mapper, localize-only or viewer")
      ->check(CLI::IsMember({"mapper", "localize-only", "viewer"}))
      ->capture_default_str();
  std::string rotate_robot, rotate_map, revoke_robot, revoke_map;
  CLI::App* robots_rotate = robots->add_subcommand(
      "rotate", "Give a robot a new token (prints it); the old one stops working, its session ends");
  robots_rotate->add_option("robot_id", rotate_robot, "Robot id")->required();
  robots_rotate->add_option("--map", rotate_map, "Map id")->required();
  CLI::App* robots_revoke =
      robots->add_subcommand("revoke", "End a robot's registration; its token stops working");
  robots_revoke->add_option("robot_id", revoke_robot, "Robot id")->required();
  robots_revoke->add_option("--map", revoke_map, "Map id")->required();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);  // prints help, or the error with a hint
    return code == 0 ? 0 : kExitUsage;
  }

  if (health->parsed()) return RunHealth(global, service);
  if (replay->parsed()) return RunReplay(global, replay_args);
  if (pose->parsed()) return RunPose(global, pose_robot, pose_time_s);
  if (region->parsed()) return RunRegion(global, region_args);
  if (costmap->parsed()) return RunCostmap(global, costmap_args);
  if (export_cmd->parsed()) return RunExport(global, export_map, export_format, export_out);
  if (maps_list->parsed()) return RunMapsList(global);
  if (maps_create->parsed()) return RunMapsCreate(global, maps_args);
  if (maps_delete->parsed()) return RunMapsDelete(global, delete_id);
  if (robots_list->parsed()) return RunRobotsList(global, robots_map);
  if (robots_register->parsed()) {
    return RunRobotsRegister(global, register_robot, register_map, register_role);
  }
  if (robots_rotate->parsed()) return RunRobotsRotate(global, rotate_robot, rotate_map);
  if (robots_revoke->parsed()) return RunRobotsRevoke(global, revoke_robot, revoke_map);
  return kExitUsage;  // unreachable: require_subcommand(1)
}

}  // namespace

int main(int argc, char** argv) {
  // Errors are values inside; this only keeps a surprise (e.g. std::bad_alloc) from ending the
  // process without a word.
  try {
    return Run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mapctl: unexpected error: %s\n", e.what());
    return 1;
  }
}

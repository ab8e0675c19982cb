#include "tests/bench/changes_bench.h"

#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>
#include <stdlib.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "client/ingest_session.h"
#include "client/map_client.h"
#include "client/replay_source.h"
#include "mapserver/v1/map.grpc.pb.h"
#include "server/config.h"
#include "server/server.h"

#include <httplib.h>

namespace mapserver::bench {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

using nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr const char* kAdminToken = "changes-bench-admin-token-0000";
constexpr double kSensorPeriodS = 0.1;

}  // namespace

int RunChangesBench(const ChangesBenchOptions& options, bool as_json) {
  spdlog::set_level(spdlog::level::warn);
  const std::string folder = options.data_dir + "/kitti-tracking-0000";
  auto source = OpenReplaySource(folder, ReplayPoses::kProvided);
  if (!source.ok()) {
    std::fprintf(stderr, "mapbench changes: %s\n", source.status().ToString().c_str());
    return 1;
  }
  const std::optional<Geodetic> origin = (*source)->FixOf(0);
  if (!origin) {
    std::fprintf(stderr, "mapbench changes: %s has no GNSS fix for its first frame\n", folder.c_str());
    return 1;
  }
  const size_t frames = std::min<size_t>((*source)->size(), static_cast<size_t>(options.frames));

  char pattern[] = "/tmp/mapbench-changes-XXXXXX";
  if (mkdtemp(pattern) == nullptr) return 1;
  ServerConfig config;
  config.data_dir = pattern;
  config.grpc.port = 0;
  config.http.port = 0;
  config.grpc.shutdown_grace_s = 1.0;
  config.auth.admin_token = kAdminToken;
  config.dynamics.estimator = options.estimator;
  auto server = MapServer::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "mapbench changes: %s\n", server.status().ToString().c_str());
    return 1;
  }
  ClientOptions admin_options;
  admin_options.token = kAdminToken;
  auto admin = MapClient::Connect((*server)->grpc_endpoint(), admin_options);
  if (!admin.ok()) return 1;
  MapSpec spec;
  spec.map_id = "changes";
  spec.origin = *origin;
  if (auto created = admin->CreateMap(spec); !created.ok()) {
    std::fprintf(stderr, "mapbench changes: %s\n", created.status().ToString().c_str());
    return 1;
  }
  auto token = admin->RegisterRobot("robot", "changes", RobotRole::kMapper);
  if (!token.ok()) return 1;

  // The robot sends one frame at a time; after scan k is integrated (and before k + 1 is sent)
  // each form is read from since_version = k - 1, which is exactly the blocks scan k changed,
  // each once, so no form gains from a reader falling behind (a block changed twice before it
  // is read goes out once).
  ClientOptions robot_options;
  robot_options.token = *token;
  auto robot = MapClient::Connect((*server)->grpc_endpoint(), robot_options);
  if (!robot.ok()) return 1;
  IngestOptions ingest;
  ingest.robot_id = "robot";
  ingest.map_id = "changes";
  auto session = IngestSession::Open(*robot, ingest);
  if (!session.ok()) {
    std::fprintf(stderr, "mapbench changes: %s\n", session.status().ToString().c_str());
    return 1;
  }
  const std::string auth = std::string("Bearer ") + kAdminToken;
  auto channel = grpc::CreateChannel((*server)->grpc_endpoint(), grpc::InsecureChannelCredentials());
  auto stub = v1::MapService::NewStub(channel);
  // gRPC: the changes after `since` in `content`, until `count` blocks came (0: learn the count
  // from a quiet second). Returns (blocks, bytes).
  const auto grpc_form = [&](uint64_t since, v1::ChangeContent content, uint64_t count) {
    grpc::ClientContext context;
    context.AddMetadata("authorization", auth);
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(count == 0 ? 2 : 60));
    v1::StreamChangesRequest request;
    request.set_map_id("changes");
    request.set_since_version(since);
    request.set_content(content);
    auto reader = stub->StreamChanges(&context, request);
    v1::BlockChange change;
    uint64_t blocks = 0, bytes = 0;
    while ((count == 0 || blocks < count) && reader->Read(&change)) {
      ++blocks;
      bytes += change.ByteSizeLong();
    }
    context.TryCancel();
    while (reader->Read(&change)) {
    }
    reader->Finish();
    return std::make_pair(blocks, bytes);
  };
  // HTTP: body bytes of /changes from `since` with `query` until `count` block events came.
  const auto http_form = [&](uint64_t since, const std::string& query, uint64_t count) {
    httplib::Client http("127.0.0.1", (*server)->http_port());
    http.set_read_timeout(60, 0);
    uint64_t blocks = 0, bytes = 0;
    std::string tail;  // the last bytes of the previous piece: "event: block" may straddle two
    http.Get("/api/v1/maps/changes/changes?since_version=" + std::to_string(since) + query, {{"Authorization", auth}},
             [&](const char* data, size_t size) {
               bytes += size;
               std::string window = tail + std::string(data, size);
               // The tail is one byte shorter than the marker: no match lies wholly in it.
               for (size_t at = window.find("event: block"); at != std::string::npos;
                    at = window.find("event: block", at + 1)) {
                 ++blocks;
               }
               tail = window.size() > 11 ? window.substr(window.size() - 11) : window;
               return blocks < count;
             });
    return std::make_pair(blocks, bytes);
  };
  const std::vector<std::string> names = {"http_json_cells", "http_packed_cells_base64", "http_keys_only",
                                          "grpc_packed_cells", "grpc_keys_only"};
  std::vector<uint64_t> bytes(names.size(), 0);
  uint64_t blocks_changed = 0;
  const auto wait_for_version = [&](uint64_t want) {
    const auto give_up = Clock::now() + std::chrono::minutes(2);
    uint64_t version = 0;
    while (version < want && Clock::now() < give_up) {
      RegionQuery probe;
      probe.map_id = "changes";
      probe.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
      if (auto r = admin->GetRegion(probe); r.ok()) version = r->map_version;
      if (version < want) std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return version >= want;
  };
  for (size_t i = 0; i < frames; ++i) {
    auto f = (*source)->Read(i);
    if (!f.ok()) return 1;
    IngestFrame frame;
    frame.seq = i + 1;
    frame.scan = f->scan;
    frame.scan.timestamp_s = kSensorPeriodS * static_cast<double>(i);
    frame.T_odom_base = f->T_odom_base;
    frame.T_base_sensor = f->T_base_sensor;
    frame.T_map_sensor = f->T_map_sensor;
    if (Status s = (*session)->Send(std::move(frame)); !s.ok()) return 1;
    if (!wait_for_version(i + 1)) {
      std::fprintf(stderr, "mapbench changes: scan %zu not integrated\n", i + 1);
      return 1;
    }
    const uint64_t since = i;
    const auto [count, keys_bytes] = grpc_form(since, v1::CHANGE_CONTENT_KEYS_ONLY, 0);
    blocks_changed += count;
    bytes[4] += keys_bytes;
    bytes[3] += grpc_form(since, v1::CHANGE_CONTENT_CELLS, count).second;
    bytes[0] += http_form(since, "", count).second;
    bytes[1] += http_form(since, "&format=binary", count).second;
    bytes[2] += http_form(since, "&cells=false", count).second;
  }
  if (Status s = (*session)->Finish(120.0); !s.ok()) return 1;
  (*server)->Shutdown();
  std::error_code ignored;
  std::filesystem::remove_all(pattern, ignored);

  const double json_bytes = static_cast<double>(bytes[0]);
  json forms = json::object();
  for (size_t k = 0; k < names.size(); ++k) {
    forms[names[k]] = {{"bytes", bytes[k]},
                       {"bytes_per_scan", static_cast<double>(bytes[k]) / static_cast<double>(frames)},
                       {"bytes_per_block", static_cast<double>(bytes[k]) / static_cast<double>(blocks_changed)},
                       {"share_of_http_json", static_cast<double>(bytes[k]) / json_bytes}};
  }
  const json out = {{"benchmark", "changes"},
                    {"data", "kitti-tracking-0000 (real HDL-64 scans, OXTS poses provided)"},
                    {"estimator", options.estimator},
                    {"scans", frames},
                    {"blocks_changed_per_scan", static_cast<double>(blocks_changed) / static_cast<double>(frames)},
                    {"method", "after each scan, every form read from since_version = scan - 1: the blocks "
                               "that scan changed, each once"},
                    {"forms", forms}};
  if (as_json) {
    std::cout << out.dump(2) << "\n";
  } else {
    std::printf("%zu scans, %.0f blocks changed per scan\n", frames,
                static_cast<double>(blocks_changed) / static_cast<double>(frames));
    for (size_t k = 0; k < names.size(); ++k) {
      std::printf("%-26s %12.0f bytes/scan (%6.2f %% of JSON)\n", names[k].c_str(),
                  static_cast<double>(bytes[k]) / static_cast<double>(frames),
                  100.0 * static_cast<double>(bytes[k]) / json_bytes);
    }
  }
  return 0;
}

}  // namespace mapserver::bench

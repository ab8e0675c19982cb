// The HTTP mirror of the queries (server/api/http_api.h) over a real loopback HTTP connection,
// the server started in-process by MapServer::Start on free ports, on a map of real
// kitti00-semantic-mini scans: region JSON and binary answers equal the gRPC GetRegion answer
// cell by cell, costmaps equal gRPC GetCostmap, bad parameters give 400 naming the field, unknown
// maps and robots 404, /metrics is Prometheus text with the map's counters, openapi.json lists
// every path, the change stream (SSE) delivers the blocks of a newly integrated scan, and a pose
// integrated by the ingest hub is served as JSON.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <cstdio>

#include "common/packed_cells.h"
#include "mapserver/v1/map.grpc.pb.h"
#include "server/api/http_api.h"
#include "server/api/http_json.h"
#include "server/http/http_server.h"
#include "server/api/map_service.h"
#include "server/config.h"
#include "server/data_dir.h"
#include "server/core/mapping/keys.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"
#include "server/server.h"
#include "tests/server/server_test_util.h"
#include "tests/testdata/testdata.h"
#include "tests/testdata/prometheus_text.h"

#include <httplib.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <mutex>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

namespace mapserver {
namespace {

namespace v1 = ::mapserver::v1;
using nlohmann::json;

constexpr auto kCallTimeout = std::chrono::seconds(20);
constexpr const char* kMap = "kitti00";

ServerConfig TestConfig(const std::string& data_dir) {
  ServerConfig config;
  config.data_dir = data_dir;
  config.grpc.port = 0;
  config.http.port = 0;
  config.grpc.shutdown_grace_s = 1.0;
  config.log.level = LogLevel::kWarn;
  // The query semantics are tested here; tokens in tests/integration/security_test.cc.
  config.auth.enabled = false;
  return config;
}

std::vector<PackedCell> Decode(const std::string& data, uint64_t count) {
  auto decoded = DecodePackedCells(data, count);
  EXPECT_TRUE(decoded.ok()) << decoded.status().ToString();
  return decoded.ok() ? *decoded : std::vector<PackedCell>{};
}

// The cells of a JSON "cells" array, narrowed back to the floats they were written from.
std::vector<PackedCell> CellsOf(const json& cells) {
  std::vector<PackedCell> out;
  for (const json& c : cells) {
    PackedCell cell;
    cell.center_x_m = c.at("center_m").at(0).get<float>();
    cell.center_y_m = c.at("center_m").at(1).get<float>();
    cell.center_z_m = c.at("center_m").at(2).get<float>();
    cell.reflectance = c.at("reflectance").get<float>();
    cell.p_static = c.at("p_static").get<float>();
    cell.p_movable = c.at("p_movable").get<float>();
    cell.p_moving = c.at("p_moving").get<float>();
    cell.last_break_scan = c.at("last_break_scan").get<uint32_t>();
    out.push_back(cell);
  }
  return out;
}

class HttpApiTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { frames_ = new std::vector<readers::LabelledScan>(testing::KittiFrames(4)); }
  static void TearDownTestSuite() {
    delete frames_;
    frames_ = nullptr;
  }

  void SetUp() override {
    ASSERT_EQ(frames_->size(), 4u);
    auto server = MapServer::Start(TestConfig(dir_.File("data")));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(-1);
    channel_ = grpc::CreateCustomChannel(server_->grpc_endpoint(), grpc::InsecureChannelCredentials(),
                                         arguments);
    maps_ = v1::MapService::NewStub(channel_);
    http_ = std::make_unique<httplib::Client>("127.0.0.1", server_->http_port());
    http_->set_read_timeout(20, 0);
    NewMap map;
    map.map_id = kMap;
    map.origin = {49.01, 8.41, 115.0};
    ASSERT_TRUE(server_->runtime().CreateMap(map).ok());
    for (size_t i = 0; i < 2; ++i) testing::IntegrateReported(server_->runtime(), kMap, testing::InputOf((*frames_)[i]));
  }
  void TearDown() override {
    http_.reset();
    maps_.reset();
    channel_.reset();
    if (server_ != nullptr) server_->Shutdown();
    server_.reset();
  }

  std::shared_ptr<MapHandle> Handle() {
    auto handle = server_->runtime().FindMap(kMap);
    EXPECT_TRUE(handle.ok());
    return handle.ok() ? *handle : nullptr;
  }

  // GET `path`; the parsed JSON body (expects a JSON content type and status `status`).
  json GetJson(const std::string& path, int status = 200) {
    auto result = http_->Get(path.c_str());
    EXPECT_TRUE(result) << path << ": " << httplib::to_string(result.error());
    if (!result) return {};
    EXPECT_EQ(result->status, status) << path << ": " << result->body;
    EXPECT_EQ(result->get_header_value("Content-Type"), "application/json") << path;
    return json::parse(result->body, nullptr, false);
  }

  // Expects a 4xx JSON error with `code` whose message starts with `prefix`.
  void ExpectError(const std::string& path, int status, const std::string& code,
                   const std::string& prefix) {
    const json body = GetJson(path, status);
    ASSERT_TRUE(body.contains("error")) << path << ": " << body.dump();
    EXPECT_EQ(body["error"]["code"], code) << path;
    const std::string message = body["error"]["message"];
    EXPECT_EQ(message.rfind(prefix, 0), 0u) << path << ": " << message;
  }

  v1::GetRegionResponse GrpcRegion(const v1::GetRegionRequest& request) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + kCallTimeout);
    v1::GetRegionResponse response;
    const grpc::Status status = maps_->GetRegion(&context, request, &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return response;
  }

  static std::vector<readers::LabelledScan>* frames_;
  testdata::TempDir dir_;
  std::unique_ptr<MapServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::MapService::Stub> maps_;
  std::unique_ptr<httplib::Client> http_;
};

std::vector<readers::LabelledScan>* HttpApiTest::frames_ = nullptr;

v1::GetRegionRequest RegionRequest(uint32_t lod, float min_reflectance,
                                   std::vector<v1::DynamicType> types, uint32_t max_cells) {
  v1::GetRegionRequest request;
  request.set_map_id(kMap);
  v1::Box3* box = request.mutable_box_map();
  box->mutable_min_m()->set_x(-15);
  box->mutable_min_m()->set_y(-10);
  box->mutable_min_m()->set_z(-2.5);
  box->mutable_max_m()->set_x(20);
  box->mutable_max_m()->set_y(12.5);
  box->mutable_max_m()->set_z(1.5);
  request.set_lod(lod);
  request.mutable_filter()->set_min_reflectance(min_reflectance);
  for (v1::DynamicType type : types) request.mutable_filter()->add_types(type);
  request.set_max_cells(max_cells);
  return request;
}

constexpr const char* kRegionBox = "box=-15,-10,-2.5,20,12.5,1.5";

// The region answer's cells are written without a JSON tree: the text has the tree's keys in its
// order, every number reads back as the cell's float exactly, and is never longer than the tree's
// (the widened double's) text of it, for ordinary, tiny, huge, negative and integral values.
TEST(HttpJsonTest, CellTextWrittenDirectlyReadsBackAsTheCellsFloats) {
  std::vector<PackedCell> cells;
  cells.push_back(PackedCell{});
  cells.push_back(PackedCell{0.1f, -0.3f, 1e-7f, 0.5f, 1.f / 3.f, 2.f / 3.f, 0.f, 4294967295u});
  cells.push_back(PackedCell{1e8f, -123456.789f, 3.4e38f, 1e-38f, 1.f, 0.f, 1e-45f, 7u});
  uint32_t state = 12345;
  const auto next = [&] {
    state = state * 1664525u + 1013904223u;
    return static_cast<float>(state >> 8) / static_cast<float>(1u << 24);
  };
  for (int i = 0; i < 2000; ++i) {
    cells.push_back(PackedCell{(next() - 0.5f) * 2000.f, (next() - 0.5f) * 2000.f, (next() - 0.5f) * 40.f, next(),
                               next(), next(), next(), static_cast<uint32_t>(next() * 1e6f)});
  }
  size_t text_bytes = 0, tree_bytes = 0;
  for (const PackedCell& cell : cells) {
    std::string text;
    api::AppendCellJson(cell, &text);
    const json parsed = json::parse(text);
    const json tree = api::ToJson(cell);
    std::vector<std::string> parsed_keys, tree_keys;
    for (const auto& [key, value] : parsed.items()) parsed_keys.push_back(key);
    for (const auto& [key, value] : tree.items()) tree_keys.push_back(key);
    EXPECT_EQ(parsed_keys, tree_keys) << text;
    ASSERT_EQ(parsed.at("center_m").size(), 3u) << text;
    EXPECT_EQ(parsed.at("center_m").at(0).get<float>(), cell.center_x_m) << text;
    EXPECT_EQ(parsed.at("center_m").at(1).get<float>(), cell.center_y_m) << text;
    EXPECT_EQ(parsed.at("center_m").at(2).get<float>(), cell.center_z_m) << text;
    EXPECT_EQ(parsed.at("reflectance").get<float>(), cell.reflectance) << text;
    EXPECT_EQ(parsed.at("p_static").get<float>(), cell.p_static) << text;
    EXPECT_EQ(parsed.at("p_movable").get<float>(), cell.p_movable) << text;
    EXPECT_EQ(parsed.at("p_moving").get<float>(), cell.p_moving) << text;
    EXPECT_EQ(parsed.at("last_break_scan").get<uint32_t>(), cell.last_break_scan) << text;
    text_bytes += text.size();
    tree_bytes += tree.dump().size();
  }
  EXPECT_LE(text_bytes, tree_bytes);
  // A float that is not exactly a short double: its own shortest text, not the widened double's.
  std::string tenth;
  api::AppendCellJson(PackedCell{0.1f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0u}, &tenth);
  EXPECT_NE(tenth.find("[0.1,0,0]"), std::string::npos) << tenth;
}

TEST_F(HttpApiTest, RegionJsonEqualsTheGrpcAnswerCellByCell) {
  struct Case {
    std::string query;
    v1::GetRegionRequest request;
  };
  const std::vector<Case> cases = {
      {"", RegionRequest(0, 0.f, {}, 0)},
      {"&min_reflectance=0.5&types=static,movable", RegionRequest(0, 0.5f, {v1::DYNAMIC_TYPE_STATIC, v1::DYNAMIC_TYPE_MOVABLE}, 0)},
      {"&lod=2&types=moving", RegionRequest(2, 0.f, {v1::DYNAMIC_TYPE_MOVING}, 0)},
      {"&max_cells=100", RegionRequest(0, 0.f, {}, 100)},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.query);
    const json body = GetJson(std::string("/api/v1/maps/kitti00/region?") + kRegionBox + c.query);
    const v1::GetRegionResponse expected = GrpcRegion(c.request);
    ASSERT_TRUE(body.is_object());
    EXPECT_EQ(body["map_version"].get<uint64_t>(), expected.map_version());
    EXPECT_EQ(body["map_version"].get<uint64_t>(), 2u);
    EXPECT_EQ(body["cell_size_m"].get<double>(), expected.cells().cell_size_m());
    EXPECT_EQ(body["truncated"].get<bool>(), expected.truncated());
    EXPECT_EQ(body["count"].get<uint32_t>(), expected.cells().count());
    const std::vector<PackedCell> cells = CellsOf(body["cells"]);
    EXPECT_EQ(cells, Decode(expected.cells().data(), expected.cells().count()));
  }
  // The cases are not vacuous: real cells, and a truncated answer.
  EXPECT_GT(GetJson(std::string("/api/v1/maps/kitti00/region?") + kRegionBox)["count"].get<int>(), 1000);
  EXPECT_TRUE(GetJson(std::string("/api/v1/maps/kitti00/region?") + kRegionBox + "&max_cells=100")["truncated"]);
}

TEST_F(HttpApiTest, BinaryRegionDecodesToTheSameCells) {
  const v1::GetRegionResponse expected = GrpcRegion(RegionRequest(1, 0.2f, {}, 0));
  const std::vector<PackedCell> expected_cells = Decode(expected.cells().data(), expected.cells().count());
  ASSERT_FALSE(expected_cells.empty());
  const std::string path = std::string("/api/v1/maps/kitti00/region?") + kRegionBox + "&lod=1&min_reflectance=0.2";
  // Both ways of asking for binary.
  for (int way = 0; way < 2; ++way) {
    SCOPED_TRACE(way);
    httplib::Result result = way == 0 ? http_->Get((path + "&format=binary").c_str())
                                      : http_->Get(path.c_str(), {{"Accept", "application/octet-stream"}});
    ASSERT_TRUE(result);
    ASSERT_EQ(result->status, 200) << result->body;
    EXPECT_EQ(result->get_header_value("Content-Type"), "application/octet-stream");
    EXPECT_EQ(result->get_header_value("X-Map-Version"), std::to_string(expected.map_version()));
    EXPECT_EQ(std::stod(result->get_header_value("X-Cell-Size-M")), expected.cells().cell_size_m());
    EXPECT_EQ(result->get_header_value("X-Cell-Count"), std::to_string(expected_cells.size()));
    EXPECT_EQ(result->get_header_value("X-Truncated"), "false");
    EXPECT_EQ(Decode(result->body, expected_cells.size()), expected_cells);
  }
}

TEST_F(HttpApiTest, CostmapJsonEqualsTheGrpcAnswer) {
  v1::GetCostmapRequest request;
  request.set_map_id(kMap);
  request.mutable_box_map()->mutable_min_m()->set_x(-20);
  request.mutable_box_map()->mutable_min_m()->set_y(-15);
  request.mutable_box_map()->mutable_max_m()->set_x(25);
  request.mutable_box_map()->mutable_max_m()->set_y(15.1);
  request.set_z_min_m(-2.0);
  request.set_z_max_m(0.5);
  request.set_resolution_m(0.4);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + kCallTimeout);
  v1::GetCostmapResponse expected;
  ASSERT_TRUE(maps_->GetCostmap(&context, request, &expected).ok());

  const json body = GetJson("/api/v1/maps/kitti00/costmap?box=-20,-15,25,15.1&z=-2,0.5&resolution=0.4");
  ASSERT_TRUE(body.is_object());
  EXPECT_EQ(body["map_version"].get<uint64_t>(), expected.map_version());
  EXPECT_EQ(body["origin_m"][0].get<double>(), expected.origin_map_m().x());
  EXPECT_EQ(body["origin_m"][1].get<double>(), expected.origin_map_m().y());
  EXPECT_EQ(body["resolution_m"].get<double>(), expected.resolution_m());
  EXPECT_EQ(body["width"].get<uint32_t>(), expected.width());
  EXPECT_EQ(body["height"].get<uint32_t>(), expected.height());
  std::vector<int> occupancy, dominant;
  for (char ch : expected.occupancy()) occupancy.push_back(static_cast<unsigned char>(ch));
  for (char ch : expected.dominant_type()) dominant.push_back(static_cast<unsigned char>(ch));
  EXPECT_EQ(body["occupancy"].get<std::vector<int>>(), occupancy);
  EXPECT_EQ(body["dominant_type"].get<std::vector<int>>(), dominant);
  // Not vacuous: some columns are observed, some are occupied by a known type.
  EXPECT_TRUE(std::any_of(occupancy.begin(), occupancy.end(), [](int o) { return o <= 100; }));
  EXPECT_TRUE(std::any_of(dominant.begin(), dominant.end(), [](int t) { return t != 0; }));
}

TEST_F(HttpApiTest, BadParametersGive400NamingTheField) {
  const std::string region = "/api/v1/maps/kitti00/region";
  ExpectError(region, 400, "INVALID_ARGUMENT", "box: required");
  ExpectError(region + "?box=1,2,3", 400, "INVALID_ARGUMENT", "box: expected 6");
  ExpectError(region + "?box=0,0,0,1,x,1", 400, "INVALID_ARGUMENT", "box[4]: not a finite number");
  ExpectError(region + "?box=0,0,0,1,nan,1", 400, "INVALID_ARGUMENT", "box[4]: not a finite number");
  ExpectError(region + "?box=0,0,0,-1,1,1", 400, "INVALID_ARGUMENT", "box_map.max_m.x: must exceed");
  ExpectError(region + "?box=0,0,0,1,1,1&lod=9", 400, "INVALID_ARGUMENT", "lod: expected an integer in [0, 8]");
  ExpectError(region + "?box=0,0,0,1,1,1&lod=-1", 400, "INVALID_ARGUMENT", "lod:");
  ExpectError(region + "?box=0,0,0,1,1,1&min_reflectance=1.5", 400, "INVALID_ARGUMENT", "min_reflectance:");
  ExpectError(region + "?box=0,0,0,1,1,1&types=static,cars", 400, "INVALID_ARGUMENT",
              "types[1]: must be static, movable or moving");
  ExpectError(region + "?box=0,0,0,1,1,1&max_cells=abc", 400, "INVALID_ARGUMENT", "max_cells:");
  ExpectError(region + "?box=0,0,0,1,1,1&format=xml", 400, "INVALID_ARGUMENT", "format: must be json or binary");
  ExpectError(region + "?box=0,0,0,1,1,1&boxx=1", 400, "INVALID_ARGUMENT", "boxx: unknown parameter");
  const std::string costmap = "/api/v1/maps/kitti00/costmap";
  ExpectError(costmap + "?z=0,1", 400, "INVALID_ARGUMENT", "box: required");
  ExpectError(costmap + "?box=0,0,1,1", 400, "INVALID_ARGUMENT", "z: required");
  ExpectError(costmap + "?box=0,0,1,1&z=1,0", 400, "INVALID_ARGUMENT", "z_max_m: must be at least z_min_m");
  ExpectError(costmap + "?box=0,1,1,0&z=0,1", 400, "INVALID_ARGUMENT", "box_map.max_m.y: must exceed");
  ExpectError(costmap + "?box=0,0,1,1&z=0,1&resolution=0.01", 400, "INVALID_ARGUMENT", "resolution_m:");
  ExpectError(costmap + "?box=0,0,1,1&z=0,1&resolution=-1", 400, "INVALID_ARGUMENT", "resolution:");
  ExpectError("/api/v1/maps/kitti00/changes?since_version=x", 400, "INVALID_ARGUMENT", "since_version:");
  ExpectError("/api/v1/maps/kitti00/changes?cells=maybe", 400, "INVALID_ARGUMENT", "cells: expected true or false");
  ExpectError("/api/v1/robots/car/pose?timestamp_s=soon", 400, "INVALID_ARGUMENT", "timestamp_s:");
  ExpectError("/api/v1/maps/bad%20id", 400, "INVALID_ARGUMENT", "map_id:");
}

TEST_F(HttpApiTest, UnknownMapsRobotsAndPathsGive404) {
  ExpectError("/api/v1/maps/nowhere", 404, "NOT_FOUND", "map_id: unknown map");
  ExpectError(std::string("/api/v1/maps/nowhere/region?") + kRegionBox, 404, "NOT_FOUND", "map_id: unknown map");
  ExpectError("/api/v1/maps/nowhere/costmap?box=0,0,1,1&z=0,1", 404, "NOT_FOUND", "map_id: unknown map");
  ExpectError("/api/v1/maps/nowhere/changes", 404, "NOT_FOUND", "map_id: unknown map");
  ExpectError("/api/v1/robots/nobody/pose", 404, "NOT_FOUND", "robot_id: no pose");
  ExpectError("/api/v1/teleport", 404, "NOT_FOUND", "path: no such endpoint");
}

TEST_F(HttpApiTest, MapsAreListedAndShown) {
  NewMap second;
  second.map_id = "b-second";
  second.voxel_size_m = 0.5;
  second.ray_tracing = "every_ray";
  ASSERT_TRUE(server_->runtime().CreateMap(second).ok());
  const json list = GetJson("/api/v1/maps");
  ASSERT_EQ(list["maps"].size(), 2u);
  EXPECT_EQ(list["maps"][0]["map_id"], "b-second");
  EXPECT_EQ(list["maps"][1]["map_id"], kMap);
  const json map = GetJson("/api/v1/maps/kitti00");
  EXPECT_EQ(map, list["maps"][1]);
  EXPECT_EQ(map["map_version"].get<uint64_t>(), 2u);
  EXPECT_EQ(map["voxel_size_m"].get<double>(), 0.2);
  EXPECT_EQ(map["origin"]["lat_deg"].get<double>(), 49.01);
  EXPECT_EQ(map["block_size_cells"].get<uint32_t>(), static_cast<uint32_t>(mapping::kBlockSide));
  EXPECT_EQ(list["maps"][0]["voxel_size_m"].get<double>(), 0.5);
  EXPECT_EQ(map["ray_tracing"], "end_cell");  // the server's maps.ray_tracing
  EXPECT_EQ(list["maps"][0]["ray_tracing"], "every_ray");
}

TEST_F(HttpApiTest, MetricsAreValidPrometheusTextWithTheMapsCounters) {
  GetJson("/api/v1/maps");  // counted below
  auto result = http_->Get("/metrics");
  ASSERT_TRUE(result);
  ASSERT_EQ(result->status, 200);
  EXPECT_EQ(result->get_header_value("Content-Type").rfind("text/plain; version=0.0.4", 0), 0u);
  const std::regex help(R"(^# HELP ([a-zA-Z_:][a-zA-Z0-9_:]*) .+$)");
  const std::regex type(R"(^# TYPE ([a-zA-Z_:][a-zA-Z0-9_:]*) (counter|gauge|histogram)$)");
  const std::regex sample(
      R"(^([a-zA-Z_:][a-zA-Z0-9_:]*)(\{[a-zA-Z_][a-zA-Z0-9_]*="[^"\\]*"(,[a-zA-Z_][a-zA-Z0-9_]*="[^"\\]*")*\})? ([0-9]+(\.[0-9]+)?)$)");
  std::istringstream lines(result->body);
  std::string line, family;
  std::set<std::string> typed, helped;
  std::map<std::string, double> samples;
  while (std::getline(lines, line)) {
    std::smatch m;
    if (std::regex_match(line, m, help)) {
      EXPECT_TRUE(helped.insert(m[1]).second) << "HELP twice: " << line;
      family = m[1];
    } else if (std::regex_match(line, m, type)) {
      EXPECT_EQ(m[1], family) << "TYPE after its HELP: " << line;
      EXPECT_TRUE(typed.insert(m[1]).second) << "TYPE twice: " << line;
    } else if (std::regex_match(line, m, sample)) {
      const std::string name = m[1];
      const bool histogram_part = name == family + "_bucket" || name == family + "_sum" || name == family + "_count";
      EXPECT_TRUE(name == family || histogram_part) << "sample inside its family: " << line;
      samples[std::string(m[1]) + std::string(m[2])] = std::stod(m[4]);
    } else {
      ADD_FAILURE() << "not Prometheus text: \"" << line << "\"";
    }
  }
  const auto stats = Handle()->map().Stats();
  EXPECT_EQ(samples["mapserver_maps"], 1.0);
  EXPECT_EQ(samples["mapserver_map_scans{map=\"kitti00\"}"], 2.0);
  EXPECT_EQ(samples["mapserver_map_version{map=\"kitti00\"}"], 2.0);
  EXPECT_EQ(samples["mapserver_map_known_cells{map=\"kitti00\"}"], static_cast<double>(stats.known_cells));
  EXPECT_GT(stats.known_cells, 1000u);
  EXPECT_EQ(samples["mapserver_map_memory_bytes{map=\"kitti00\"}"], static_cast<double>(stats.memory_bytes));
  EXPECT_EQ(samples.count("mapserver_ingest_pending_frames{map=\"kitti00\"}"), 1u);
  // The server bounds map memory by default (maps.memory_budget_bytes 0: half the machine).
  EXPECT_EQ(samples["mapserver_map_resident_blocks{map=\"kitti00\"}"], static_cast<double>(stats.resident_blocks));
  EXPECT_EQ(stats.resident_blocks, stats.blocks);
  EXPECT_EQ(samples["mapserver_block_cache_limit_bytes"], static_cast<double>(MemoryBudgetBytes(0)));
  EXPECT_GT(samples["mapserver_block_cache_bytes"], 0.0);
  EXPECT_EQ(samples.count("mapserver_map_block_evictions_total{map=\"kitti00\"}"), 1u);
  EXPECT_EQ(samples["mapserver_http_api_requests_total{route=\"/api/v1/maps\",code=\"200\"}"], 1.0);
}

TEST_F(HttpApiTest, OpenApiDocumentIsValidJsonListingEveryPath) {
  const json document = GetJson("/api/v1/openapi.json");
  ASSERT_TRUE(document.is_object());
  EXPECT_EQ(document["openapi"].get<std::string>().rfind("3.0", 0), 0u);
  std::set<std::string> paths;
  for (const auto& [path, item] : document["paths"].items()) {
    paths.insert(path);
    ASSERT_FALSE(item.empty()) << path;
    for (const auto& [method, operation] : item.items()) {
      EXPECT_TRUE(method == "get" || method == "post" || method == "delete") << path << " " << method;
      EXPECT_TRUE(operation.contains("responses")) << path << " " << method;
      // Every path template parameter is declared.
      for (const char* name : {"map_id", "robot_id"}) {
        if (path.find(std::string("{") + name + "}") == std::string::npos) continue;
        bool declared = false;
        for (const json& p : operation["parameters"]) declared |= p["name"] == name && p["in"] == "path";
        EXPECT_TRUE(declared) << path << " " << method << " " << name;
      }
    }
  }
  const std::set<std::string> expected = {
      "/api/v1/maps", "/api/v1/maps/{map_id}", "/api/v1/maps/{map_id}/region",
      "/api/v1/maps/{map_id}/costmap", "/api/v1/maps/{map_id}/changes",
      "/api/v1/maps/{map_id}/robots", "/api/v1/maps/{map_id}/robots/{robot_id}/token",
      "/api/v1/maps/{map_id}/robots/{robot_id}", "/api/v1/maps/{map_id}/poses", "/api/v1/maps/{map_id}/route",
      "/api/v1/maps/{map_id}/roads.geojson", "/api/v1/robots/{robot_id}/pose",
      "/api/v1/robots/{robot_id}/trajectory", "/api/v1/openapi.json", "/metrics", "/healthz", "/readyz"};
  EXPECT_EQ(paths, expected);
  const auto listed = api::ApiPaths();
  EXPECT_EQ(std::set<std::string>(listed.begin(), listed.end()), expected);
  // The region query's parameters are the ones the handler accepts.
  std::set<std::string> region_params;
  for (const json& p : document["paths"]["/api/v1/maps/{map_id}/region"]["get"]["parameters"]) {
    region_params.insert(p["name"]);
  }
  EXPECT_EQ(region_params, (std::set<std::string>{"map_id", "box", "lod", "min_reflectance", "types",
                                                  "max_cells", "format", "page_token"}));
  std::set<std::string> costmap_params;
  for (const json& p : document["paths"]["/api/v1/maps/{map_id}/costmap"]["get"]["parameters"]) {
    costmap_params.insert(p["name"]);
  }
  EXPECT_EQ(costmap_params, (std::set<std::string>{"map_id", "box", "z", "resolution", "page_token"}));
  // The MapInfo schema names exactly the fields a map's JSON has.
  std::set<std::string> schema_fields, map_fields;
  for (const auto& [key, value] : document["components"]["schemas"]["MapInfo"]["properties"].items()) {
    schema_fields.insert(key);
  }
  const json map = GetJson("/api/v1/maps/kitti00");
  for (const auto& [key, value] : map.items()) map_fields.insert(key);
  EXPECT_EQ(schema_fields, map_fields);
  // Every $ref resolves.
  const std::string text = document.dump();
  const std::regex ref(R"re("\$ref":"#/components/schemas/([A-Za-z]+)")re");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), ref); it != std::sregex_iterator(); ++it) {
    EXPECT_TRUE(document["components"]["schemas"].contains((*it)[1].str())) << (*it)[1];
  }
}

// Parses "event: ...\nid: ...\ndata: ...\n\n" blocks as they arrive.
class SseParser {
 public:
  void Feed(const char* data, size_t size) {
    // Only the new bytes (and the last one before them) can complete an event.
    const size_t from = buffer_.empty() ? 0 : buffer_.size() - 1;
    buffer_.append(data, size);
    size_t end = buffer_.find("\n\n", from);
    while (end != std::string::npos) {
      std::string event = buffer_.substr(0, end);
      buffer_.erase(0, end + 2);
      end = buffer_.find("\n\n");
      std::istringstream lines(event);
      std::string line, name, payload;
      while (std::getline(lines, line)) {
        if (line.rfind("event: ", 0) == 0) name = line.substr(7);
        if (line.rfind("data: ", 0) == 0) payload = line.substr(6);
      }
      if (name.empty()) continue;  // a comment (keep-alive)
      std::lock_guard lock(mutex_);
      events_.push_back({name, std::move(payload)});
      count_ = events_.size();
    }
  }
  size_t count() const { return count_.load(); }
  // (event name, data as sent): parsing every event's cells here would cost seconds per test.
  std::vector<std::pair<std::string, std::string>> events() const {
    std::lock_guard lock(mutex_);
    return events_;
  }

 private:
  std::string buffer_;
  mutable std::mutex mutex_;
  std::vector<std::pair<std::string, std::string>> events_;
  std::atomic<size_t> count_{0};
};

using BlockKeys = std::map<std::tuple<int, int, int>, uint64_t>;

// {"key", "version"} of a block event's data, without parsing its cells: nlohmann writes an
// object's keys sorted, so both come after "cells" (no cell has a field named "key").
json KeyAndVersionOf(const std::string& data) {
  const size_t at = data.rfind("\"key\":");
  if (at == std::string::npos) return json::parse(data, nullptr, false);
  std::string tail(1, '{');
  tail.append(data, at, std::string::npos);
  return json::parse(tail, nullptr, false);
}

BlockKeys BlocksOf(const std::vector<std::pair<std::string, std::string>>& events, size_t from = 0) {
  BlockKeys keys;
  for (size_t i = from; i < events.size(); ++i) {
    const json data = KeyAndVersionOf(events[i].second);
    keys[{data["key"]["bx"].get<int>(), data["key"]["by"].get<int>(), data["key"]["bz"].get<int>()}] =
        data["version"].get<uint64_t>();
  }
  return keys;
}

// The events of the change stream at `path` once `count` have come (or kCallTimeout passed),
// and the body bytes received until then.
struct ChangeEventsRead {
  std::vector<std::pair<std::string, std::string>> events;
  size_t bytes = 0;
};
ChangeEventsRead ReadChangeEvents(int port, const std::string& path, size_t count) {
  SseParser parser;
  std::atomic<bool> stop{false};
  std::atomic<size_t> bytes{0};
  httplib::Client client("127.0.0.1", port);
  client.set_read_timeout(20, 0);
  std::thread reader([&] {
    client.Get(path, httplib::Headers{}, [&](const char* data, size_t size) {
      bytes += size;
      parser.Feed(data, size);
      return !stop.load();
    });
  });
  const auto deadline = std::chrono::steady_clock::now() + kCallTimeout;
  while (parser.count() < count && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  stop = true;
  reader.join();
  return {parser.events(), bytes.load()};
}

// The blocks changed after `since` in `map`, with their versions.
BlockKeys ChangedBlocks(const MapHandle& map, uint64_t since) {
  BlockKeys keys;
  for (const auto& [coord, version] : map.map().BlocksChangedSince(since)) keys[{coord.x, coord.y, coord.z}] = version;
  return keys;
}

TEST_F(HttpApiTest, ChangeStreamDeliversTheBlocksOfANewlyIntegratedScan) {
  const auto handle = Handle();
  ASSERT_NE(handle, nullptr);
  const BlockKeys catch_up_expected = ChangedBlocks(*handle, 1);
  ASSERT_FALSE(catch_up_expected.empty());

  SseParser parser;
  std::atomic<bool> stop{false};
  std::string content_type;
  httplib::Client client("127.0.0.1", server_->http_port());
  client.set_read_timeout(20, 0);
  std::thread reader([&] {
    auto result = client.Get(
        "/api/v1/maps/kitti00/changes?since_version=1", httplib::Headers{},
        [&](const httplib::Response& response) {
          content_type = response.get_header_value("Content-Type");
          return response.status == 200;
        },
        [&](const char* data, size_t size) {
          parser.Feed(data, size);
          return !stop.load();
        });
    EXPECT_EQ(result.error(), httplib::Error::Canceled);
  });
  auto wait_for = [&](size_t count) {
    const auto deadline = std::chrono::steady_clock::now() + kCallTimeout;
    while (parser.count() < count && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  };
  wait_for(catch_up_expected.size());
  const auto caught_up = parser.events();
  EXPECT_EQ(BlocksOf(caught_up), catch_up_expected) << caught_up.size() << " of " << catch_up_expected.size();

  // A new real scan: its changed blocks arrive live, each with the block's current cells.
  const auto stats = testing::IntegrateReported(server_->runtime(), kMap, testing::InputOf((*frames_)[2]));
  ASSERT_EQ(stats.version, 3u);
  const BlockKeys live_expected = ChangedBlocks(*handle, 2);
  ASSERT_FALSE(live_expected.empty());
  wait_for(caught_up.size() + live_expected.size());
  const auto events = parser.events();
  stop = true;
  reader.join();
  EXPECT_EQ(content_type, "text/event-stream");
  EXPECT_EQ(events.size(), caught_up.size() + live_expected.size());
  EXPECT_EQ(BlocksOf(events, caught_up.size()), live_expected);
  // Every event is a block; the cells of every 20th are checked against the block's cells now.
  for (size_t i = caught_up.size(); i < events.size(); ++i) {
    EXPECT_EQ(events[i].first, "block");
    if ((i - caught_up.size()) % 20 != 0) continue;
    const json data = json::parse(events[i].second, nullptr, false);
    mapping::BlockCoord key;
    key.x = data["key"]["bx"];
    key.y = data["key"]["by"];
    key.z = data["key"]["bz"];
    const v1::BlockChange now = service::ReadBlockChange(*handle, key);
    EXPECT_EQ(data["version"].get<uint64_t>(), 3u);
    EXPECT_EQ(CellsOf(data["cells"]), Decode(now.cells().data(), now.cells().count()));
    EXPECT_EQ(data["count"].get<uint32_t>(), now.cells().count());
  }
}

// cells=false: the same blocks and versions, each event only {key, version}.
TEST_F(HttpApiTest, ChangeStreamWithoutCellsListsTheSameBlocks) {
  const auto handle = Handle();
  ASSERT_NE(handle, nullptr);
  const BlockKeys expected = ChangedBlocks(*handle, 0);
  ASSERT_GT(expected.size(), 100u);
  const ChangeEventsRead read =
      ReadChangeEvents(server_->http_port(), "/api/v1/maps/kitti00/changes?since_version=0&cells=false", expected.size());
  const auto& events = read.events;
  EXPECT_EQ(BlocksOf(events), expected);
  for (const auto& [type, text] : events) {
    EXPECT_EQ(type, "block");
    const json data = json::parse(text, nullptr, false);
    EXPECT_EQ(data.size(), 2u) << data.dump();  // key and version only
    EXPECT_FALSE(data.contains("cells"));
  }
  EXPECT_LT(read.bytes, 120 * events.size() + 64);
}

// format=binary: the same blocks, each with its cells as the packed records in base64, equal
// to the block's cells; a bad format is 400 naming it.
TEST_F(HttpApiTest, ChangeStreamInBinaryCarriesEachBlocksPackedCells) {
  const auto handle = Handle();
  ASSERT_NE(handle, nullptr);
  const BlockKeys expected = ChangedBlocks(*handle, 0);
  const auto events =
      ReadChangeEvents(server_->http_port(), "/api/v1/maps/kitti00/changes?since_version=0&format=binary", expected.size())
          .events;
  EXPECT_EQ(BlocksOf(events), expected);
  for (size_t i = 0; i < events.size(); i += 20) {
    const json data = json::parse(events[i].second, nullptr, false);
    ASSERT_TRUE(data.contains("cells_base64")) << events[i].second.substr(0, 200);
    EXPECT_FALSE(data.contains("cells"));
    mapping::BlockCoord key;
    key.x = data["key"]["bx"];
    key.y = data["key"]["by"];
    key.z = data["key"]["bz"];
    const v1::BlockChange now = service::ReadBlockChange(*handle, key);
    EXPECT_EQ(data["cells_base64"].get<std::string>(), api::Base64Of(now.cells().data()));
    EXPECT_EQ(data["count"].get<uint32_t>(), now.cells().count());
  }
  httplib::Client bad("127.0.0.1", server_->http_port());
  auto answer = bad.Get("/api/v1/maps/kitti00/changes?format=xml");
  ASSERT_TRUE(answer);
  EXPECT_EQ(answer->status, 400);
  EXPECT_NE(answer->body.find("format: must be json or binary"), std::string::npos) << answer->body;
}

TEST(HttpJsonTest, Base64MatchesRfc4648) {
  EXPECT_EQ(api::Base64Of(""), "");
  EXPECT_EQ(api::Base64Of("f"), "Zg==");
  EXPECT_EQ(api::Base64Of("fo"), "Zm8=");
  EXPECT_EQ(api::Base64Of("foo"), "Zm9v");
  EXPECT_EQ(api::Base64Of("foobar"), "Zm9vYmFy");
  EXPECT_EQ(api::Base64Of(std::string("\xff\x00\xfe", 3)), "/wD+");
}

TEST_F(HttpApiTest, ChangeStreamEndsWhenTheServerShutsDown) {
  httplib::Client client("127.0.0.1", server_->http_port());
  client.set_read_timeout(20, 0);
  std::atomic<size_t> bytes{0};
  std::thread reader([&] {
    auto result = client.Get("/api/v1/maps/kitti00/changes?since_version=2",
                             [&](const char* /*data*/, size_t size) {
                               bytes += size;
                               return true;
                             });
    EXPECT_TRUE(result) << httplib::to_string(result.error());
  });
  // Wait for the stream to be open (its first keep-alive comment).
  const auto deadline = std::chrono::steady_clock::now() + kCallTimeout;
  while (bytes.load() == 0 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_GT(bytes.load(), 0u);
  const auto start = std::chrono::steady_clock::now();
  server_->Shutdown();
  reader.join();
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(10));
}

// The pose route on a hub of its own (MapServer does not expose its hub): a real frame
// integrated by IngestHub::ReplayRecord, with a provided pose, is served as JSON.
TEST(HttpApiPoseTest, PoseOfAnIntegratedFrameIsServedAsJson) {
  testdata::TempDir dir;
  MapRuntime::Options options;
  options.data_dir = dir.path();
  options.flush_interval_s = 0.0;
  auto runtime = OpenDataDirRuntime(options);
  ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
  NewMap map;
  map.map_id = "m";
  ASSERT_TRUE((*runtime)->CreateMap(map).ok());
  IngestHub hub(**runtime, IngestHubOptions{});

  const std::vector<readers::LabelledScan> frames = testing::KittiFrames(1);
  ASSERT_EQ(frames.size(), 1u);
  v1::ScanFrame frame;
  frame.set_seq(5);
  frame.set_timestamp_s(100.25);
  frame.set_point_count(static_cast<uint32_t>(frames[0].points_sensor.size()));
  std::string points(frames[0].points_sensor.size() * 16, '\0');
  for (size_t i = 0; i < frames[0].points_sensor.size(); ++i) {
    const PointXYZI& p = frames[0].points_sensor[i];
    const float v[4] = {p.x, p.y, p.z, p.intensity};
    std::memcpy(points.data() + i * 16, v, 16);
  }
  frame.set_points(points);
  auto set_transform = [](v1::Transform* t, double x, double y, double z, double w, double qz) {
    t->mutable_translation_m()->set_x(x);
    t->mutable_translation_m()->set_y(y);
    t->mutable_translation_m()->set_z(z);
    t->mutable_rotation()->set_w(w);
    t->mutable_rotation()->set_z(qz);
  };
  set_transform(frame.mutable_t_odom_base(), 0, 0, 0, 1, 0);
  set_transform(frame.mutable_t_base_sensor(), 0, 0, 1.7, 1, 0);
  const double half = 0.3;
  set_transform(frame.mutable_t_map_sensor(), 3, 4, 1.7, std::cos(half), std::sin(half));
  const std::string bytes = frame.SerializeAsString();
  storage::LogRecord record;
  record.position = 1;
  record.frame = {"car-1", 5};
  record.bytes = bytes;
  auto handle = (*runtime)->FindMap("m");
  ASSERT_TRUE(handle.ok());
  const Status replayed = hub.ReplayRecord(**handle, record);
  ASSERT_TRUE(replayed.ok()) << replayed.ToString();
  auto expected = hub.GetPose("car-1", std::nullopt);
  ASSERT_TRUE(expected.ok());
  const v1::PoseEstimate proto = PoseToProto(*expected);

  const std::unique_ptr<http::Router> router = api::MakeApiRouter(runtime->get(), &hub, api::HttpApiOptions{});
  auto server = http::Server::Start(http::ServerOptions{}, router.get());
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  httplib::Client client("127.0.0.1", (*server)->port());
  auto result = client.Get("/api/v1/robots/car-1/pose");
  auto old = client.Get("/api/v1/robots/car-1/pose?timestamp_s=99");
  ASSERT_TRUE((*runtime)->RegisterRobot("car-1", "m", RegisteredRobotRole::kMapper).ok());
  auto robots = client.Get("/api/v1/maps/m/robots");
  auto metrics = client.Get("/metrics");
  (*server)->Stop();

  ASSERT_TRUE(result);
  ASSERT_EQ(result->status, 200) << result->body;
  const json pose = json::parse(result->body);
  EXPECT_EQ(pose["robot_id"], "car-1");
  EXPECT_EQ(pose["map_id"], "m");
  EXPECT_EQ(pose["seq"].get<uint64_t>(), 5u);
  EXPECT_EQ(pose["timestamp_s"].get<double>(), 100.25);
  EXPECT_EQ(pose["source"], v1::PoseSource_Name(proto.source()));
  const auto& t = proto.t_map_sensor();
  EXPECT_EQ(pose["t_map_sensor"]["translation_m"],
            json({t.translation_m().x(), t.translation_m().y(), t.translation_m().z()}));
  EXPECT_EQ(pose["t_map_sensor"]["rotation_wxyz"],
            json({t.rotation().w(), t.rotation().x(), t.rotation().y(), t.rotation().z()}));
  EXPECT_NEAR(pose["t_map_sensor"]["translation_m"][0].get<double>(), 3.0, 1e-9);
  EXPECT_NEAR(pose["t_map_sensor"]["rotation_wxyz"][3].get<double>(), std::sin(half), 1e-9);
  const auto& b = proto.t_map_base();
  EXPECT_EQ(pose["t_map_base"]["translation_m"],
            json({b.translation_m().x(), b.translation_m().y(), b.translation_m().z()}));
  ASSERT_TRUE(old);
  EXPECT_EQ(old->status, 404);
  EXPECT_NE(old->body.find("timestamp_s:"), std::string::npos) << old->body;
  // The robot's entry names who estimated its frame's probabilities.
  ASSERT_TRUE(robots);
  ASSERT_EQ(robots->status, 200) << robots->body;
  const json listed = json::parse(robots->body).at("robots");
  ASSERT_EQ(listed.size(), 1u) << robots->body;
  const json expected_sources = json::array(
      {{{"source", expected->probabilities_source}, {"first_seq", 5}, {"last_seq", 5}, {"frames", 1}}});
  EXPECT_EQ(listed[0].at("probabilities_sources"), expected_sources) << robots->body;
  EXPECT_FALSE(expected->probabilities_source.empty());

  // The replayed frame in the pipeline metrics: counted once, one observation per stage it went
  // through (replay has no durable ack, so none for durable_to_integrated), buckets cumulative.
  ASSERT_TRUE(metrics);
  ASSERT_EQ(metrics->status, 200);
  std::map<std::string, double> values = testdata::PrometheusSamples(metrics->body);
  EXPECT_EQ(values["mapserver_ingest_frames_integrated_total{map=\"m\"}"], 1.0);
  EXPECT_EQ(values["mapserver_ingest_points_integrated_total{map=\"m\"}"], static_cast<double>(frames[0].points_sensor.size()));
  for (const char* stage : {"estimate", "integrate", "durable_to_integrated"}) {
    const std::string labels = std::string("map=\"m\",stage=\"") + stage + "\"";
    const double expected_count = std::string(stage) == "durable_to_integrated" ? 0.0 : 1.0;
    EXPECT_EQ(values["mapserver_pipeline_stage_seconds_count{" + labels + "}"], expected_count) << stage;
    EXPECT_EQ(values["mapserver_pipeline_stage_seconds_bucket{" + labels + ",le=\"+Inf\"}"], expected_count) << stage;
    double previous = 0.0;
    for (double bound : LatencyHistogram::kBoundsS) {
      char le[32];
      std::snprintf(le, sizeof(le), "%g", bound);
      const std::string key = "mapserver_pipeline_stage_seconds_bucket{" + labels + ",le=\"" + le + "\"}";
      ASSERT_EQ(values.count(key), 1u) << key;
      EXPECT_GE(values[key], previous) << key;
      previous = values[key];
    }
    if (expected_count > 0) {
      EXPECT_GT(values["mapserver_pipeline_stage_seconds_sum{" + labels + "}"], 0.0) << stage;
    }
  }
  hub.Stop();
  ASSERT_TRUE((*runtime)->Close().ok());
}

TEST(HttpApiStatusTest, CodesMapToHttpStatuses) {
  EXPECT_EQ(api::HttpStatusOf(StatusCode::kInvalidArgument), 400);
  EXPECT_EQ(api::HttpStatusOf(StatusCode::kNotFound), 404);
  EXPECT_EQ(api::HttpStatusOf(StatusCode::kAlreadyExists), 409);
  EXPECT_EQ(api::HttpStatusOf(StatusCode::kUnavailable), 503);
  EXPECT_EQ(api::HttpStatusOf(StatusCode::kDataLoss), 500);
}

// Every code has its status, so that no error of a handler falls to a wrong default.
TEST(HttpApiStatusTest, EveryCodeHasItsStatus) {
  const std::vector<std::pair<StatusCode, int>> expected = {
      {StatusCode::kOk, 200},
      {StatusCode::kCancelled, 499},
      {StatusCode::kUnknown, 500},
      {StatusCode::kInvalidArgument, 400},
      {StatusCode::kDeadlineExceeded, 504},
      {StatusCode::kNotFound, 404},
      {StatusCode::kAlreadyExists, 409},
      {StatusCode::kPermissionDenied, 403},
      {StatusCode::kResourceExhausted, 429},
      {StatusCode::kFailedPrecondition, 400},
      {StatusCode::kAborted, 409},
      {StatusCode::kOutOfRange, 416},
      {StatusCode::kUnimplemented, 501},
      {StatusCode::kInternal, 500},
      {StatusCode::kUnavailable, 503},
      {StatusCode::kDataLoss, 500},
      {StatusCode::kUnauthenticated, 401},
  };
  ASSERT_EQ(expected.size(), 17u);  // every code of common/status.h
  for (const auto& [code, http_status] : expected) {
    EXPECT_EQ(api::HttpStatusOf(code), http_status) << StatusCodeName(code);
  }
}

}  // namespace
}  // namespace mapserver

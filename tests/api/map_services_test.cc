// AdminService and MapService over a real loopback gRPC channel, the server started in-process
// by MapServer::Start on free ports: maps and robots with every error case, region queries
// (filter, max_cells, lod) and costmaps against brute-force computations on the live map, the
// change stream (catch-up, then a live change), exports that OctoMap reads, and a map that comes
// back unchanged after a server restart.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <octomap/OcTree.h>

#include <array>
#include <chrono>
#include <cmath>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "common/packed_cells.h"
#include "mapserver/v1/admin.grpc.pb.h"
#include "mapserver/v1/map.grpc.pb.h"
#include "server/config.h"
#include "server/map_runtime.h"
#include "server/server.h"
#include "tests/server/server_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

namespace v1 = ::mapserver::v1;
using testing::AllCells;
using testing::IntegrateReported;
using testing::WallScan;

constexpr auto kCallTimeout = std::chrono::seconds(20);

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

class MapServicesTest : public ::testing::Test {
 protected:
  void SetUp() override { StartServer(); }
  void TearDown() override { StopServer(); }

  void StartServer() {
    auto server = MapServer::Start(TestConfig(dir_.File("data")));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(-1);  // region answers may exceed gRPC's 4 MiB default
    channel_ = grpc::CreateCustomChannel(server_->grpc_endpoint(),
                                         grpc::InsecureChannelCredentials(), arguments);
    admin_ = v1::AdminService::NewStub(channel_);
    maps_ = v1::MapService::NewStub(channel_);
  }
  void StopServer() {
    admin_.reset();
    maps_.reset();
    channel_.reset();
    if (server_ != nullptr) server_->Shutdown();
    server_.reset();
  }

  static void SetDeadline(grpc::ClientContext* context) {
    context->set_deadline(std::chrono::system_clock::now() + kCallTimeout);
  }

  grpc::Status CreateMap(const std::string& id, double voxel_size_m = 0.0,
                         v1::MapInfo* info = nullptr) {
    v1::CreateMapRequest request;
    request.set_map_id(id);
    request.mutable_origin()->set_lat_deg(49.01);
    request.mutable_origin()->set_lon_deg(8.41);
    request.mutable_origin()->set_alt_m(115.0);
    request.set_voxel_size_m(voxel_size_m);
    return CreateMapWith(request, info);
  }
  grpc::Status CreateMapWith(const v1::CreateMapRequest& request, v1::MapInfo* info = nullptr) {
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::MapInfo response;
    const grpc::Status status = admin_->CreateMap(&context, request, &response);
    if (info != nullptr) *info = response;
    return status;
  }

  grpc::Status GetRegion(const v1::GetRegionRequest& request, v1::GetRegionResponse* response) {
    grpc::ClientContext context;
    SetDeadline(&context);
    return maps_->GetRegion(&context, request, response);
  }

  grpc::Status GetCostmap(const v1::GetCostmapRequest& request, v1::GetCostmapResponse* response) {
    grpc::ClientContext context;
    SetDeadline(&context);
    return maps_->GetCostmap(&context, request, response);
  }

  // A map "wall" at 0.2 m: one wall scan from the origin, static left of y = 0 and moving right,
  // and one from (0, 0, 0.5), movable left and moving right.
  void BuildWallMap() {
    ASSERT_TRUE(CreateMap("wall").ok());
    IntegrateReported(server_->runtime(), "wall",
                      WallScan({0, 0, 0}, DynamicType::kStatic, DynamicType::kMoving).Input());
    IntegrateReported(server_->runtime(), "wall",
                      WallScan({0, 0, 0.5}, DynamicType::kMovable, DynamicType::kMoving).Input());
  }
  std::shared_ptr<MapHandle> Handle(const std::string& id) {
    auto handle = server_->runtime().FindMap(id);
    EXPECT_TRUE(handle.ok()) << handle.status().ToString();
    return handle.ok() ? *handle : nullptr;
  }

  testdata::TempDir dir_;
  std::unique_ptr<MapServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::AdminService::Stub> admin_;
  std::unique_ptr<v1::MapService::Stub> maps_;
};

void ExpectError(const grpc::Status& status, grpc::StatusCode code, const std::string& message) {
  EXPECT_EQ(status.error_code(), code) << status.error_message();
  EXPECT_EQ(status.error_message(), message);
}

void ExpectErrorPrefix(const grpc::Status& status, grpc::StatusCode code,
                       const std::string& prefix) {
  EXPECT_EQ(status.error_code(), code) << status.error_message();
  EXPECT_EQ(status.error_message().rfind(prefix, 0), 0u) << status.error_message();
}

std::vector<PackedCell> Decode(const v1::PackedCells& cells) {
  auto decoded = DecodePackedCells(cells.data(), cells.count());
  EXPECT_TRUE(decoded.ok()) << decoded.status().ToString();
  return decoded.ok() ? *decoded : std::vector<PackedCell>{};
}

v1::Box3 Box(double x0, double y0, double z0, double x1, double y1, double z1) {
  v1::Box3 box;
  box.mutable_min_m()->set_x(x0);
  box.mutable_min_m()->set_y(y0);
  box.mutable_min_m()->set_z(z0);
  box.mutable_max_m()->set_x(x1);
  box.mutable_max_m()->set_y(y1);
  box.mutable_max_m()->set_z(z1);
  return box;
}

// --- AdminService ---

TEST_F(MapServicesTest, MapsAreCreatedListedAndDeletedWithPreciseErrors) {
  v1::MapInfo info;
  ASSERT_TRUE(CreateMap("site-a", 0.0, &info).ok());
  EXPECT_EQ(info.map_id(), "site-a");
  EXPECT_DOUBLE_EQ(info.voxel_size_m(), 0.2);
  EXPECT_DOUBLE_EQ(info.max_range_m(), 80.0);
  EXPECT_EQ(info.block_size_cells(), 8u);
  EXPECT_DOUBLE_EQ(info.origin().lat_deg(), 49.01);
  EXPECT_EQ(info.map_version(), 0u);
  EXPECT_GT(info.created_timestamp_s(), 1.6e9);
  ASSERT_TRUE(CreateMap("site-b", 0.5).ok());

  ExpectError(CreateMap("site-a"), grpc::StatusCode::ALREADY_EXISTS,
              "map_id: map \"site-a\" already exists");
  ExpectError(CreateMap(""), grpc::StatusCode::INVALID_ARGUMENT, "map_id: required");
  ExpectError(CreateMap("a b"), grpc::StatusCode::INVALID_ARGUMENT,
              "map_id: character 1 is not one of [A-Za-z0-9_.-]");
  ExpectErrorPrefix(CreateMap("tiny", 0.01), grpc::StatusCode::INVALID_ARGUMENT, "voxel_size_m: ");
  {
    v1::CreateMapRequest request;
    request.set_map_id("no-origin");
    // Without an origin a map may exist (it takes the first GNSS fix), but not with roads.
    request.set_osm_path(dir_.File("nothing.osm"));
    ExpectErrorPrefix(CreateMapWith(request), grpc::StatusCode::INVALID_ARGUMENT, "origin: required with osm_path");
    request.clear_osm_path();
    request.mutable_origin()->set_lat_deg(-95);
    ExpectErrorPrefix(CreateMapWith(request), grpc::StatusCode::INVALID_ARGUMENT,
                      "origin.lat_deg: must lie in [-90, 90]");
    request.mutable_origin()->set_lat_deg(0);
    request.mutable_origin()->set_lon_deg(200);
    ExpectErrorPrefix(CreateMapWith(request), grpc::StatusCode::INVALID_ARGUMENT,
                      "origin.lon_deg: must lie in [-180, 180]");
    request.mutable_origin()->set_lon_deg(0);
    request.set_max_range_m(5000);
    ExpectErrorPrefix(CreateMapWith(request), grpc::StatusCode::INVALID_ARGUMENT, "max_range_m: ");
    request.set_max_range_m(0);
    request.set_osm_path(dir_.File("nothing.osm"));
    ExpectErrorPrefix(CreateMapWith(request), grpc::StatusCode::NOT_FOUND, "osm_path: cannot read");
  }

  {
    v1::CreateMapRequest bare;
    bare.set_map_id("bare");
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::MapInfo bare_info;
    ASSERT_TRUE(admin_->CreateMap(&context, bare, &bare_info).ok());
    EXPECT_FALSE(bare_info.has_origin());
    grpc::ClientContext delete_context;
    SetDeadline(&delete_context);
    v1::DeleteMapRequest request;
    request.set_map_id("bare");
    v1::DeleteMapResponse deleted;
    ASSERT_TRUE(admin_->DeleteMap(&delete_context, request, &deleted).ok());
  }
  {
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::ListMapsResponse list;
    ASSERT_TRUE(admin_->ListMaps(&context, {}, &list).ok());
    ASSERT_EQ(list.maps_size(), 2);
    EXPECT_EQ(list.maps(0).map_id(), "site-a");
    EXPECT_EQ(list.maps(1).map_id(), "site-b");
    EXPECT_DOUBLE_EQ(list.maps(1).voxel_size_m(), 0.5);
  }
  const auto delete_map = [&](const std::string& id) {
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::DeleteMapRequest request;
    request.set_map_id(id);
    v1::DeleteMapResponse response;
    return admin_->DeleteMap(&context, request, &response);
  };
  ASSERT_TRUE(delete_map("site-a").ok());
  ExpectError(delete_map("site-a"), grpc::StatusCode::NOT_FOUND, "map_id: unknown map \"site-a\"");
  ExpectError(delete_map(""), grpc::StatusCode::INVALID_ARGUMENT, "map_id: required");
  {
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::ListMapsResponse list;
    ASSERT_TRUE(admin_->ListMaps(&context, {}, &list).ok());
    ASSERT_EQ(list.maps_size(), 1);
    EXPECT_EQ(list.maps(0).map_id(), "site-b");
  }
}

TEST_F(MapServicesTest, RobotsAreRegisteredAndListedWithPreciseErrors) {
  ASSERT_TRUE(CreateMap("a").ok());
  ASSERT_TRUE(CreateMap("b").ok());
  const auto register_robot = [&](const std::string& robot, const std::string& map,
                                  v1::RobotRole role, std::string* token = nullptr) {
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::RegisterRobotRequest request;
    request.set_robot_id(robot);
    request.set_map_id(map);
    request.set_role(role);
    v1::RegisterRobotResponse response;
    const grpc::Status status = admin_->RegisterRobot(&context, request, &response);
    if (token != nullptr) *token = response.token();
    return status;
  };
  const auto list_robots = [&](const std::string& map, v1::ListRobotsResponse* response) {
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::ListRobotsRequest request;
    request.set_map_id(map);
    return admin_->ListRobots(&context, request, response);
  };
  std::string first_token, second_token;
  ASSERT_TRUE(register_robot("car-1", "a", v1::ROBOT_ROLE_MAPPER, &first_token).ok());
  ASSERT_TRUE(register_robot("planner", "b", v1::ROBOT_ROLE_VIEWER).ok());
  // Registering again replaces role and token.
  ASSERT_TRUE(register_robot("car-1", "a", v1::ROBOT_ROLE_LOCALIZE_ONLY, &second_token).ok());
  EXPECT_EQ(first_token.size(), 4u + 64u);  // "ms1_" + 256 random bits in hex
  EXPECT_NE(first_token, second_token);

  ExpectError(register_robot("", "a", v1::ROBOT_ROLE_MAPPER), grpc::StatusCode::INVALID_ARGUMENT,
              "robot_id: required");
  ExpectError(register_robot("car#2", "a", v1::ROBOT_ROLE_MAPPER),
              grpc::StatusCode::INVALID_ARGUMENT, "robot_id: character 3 is not one of [A-Za-z0-9_.-]");
  ExpectErrorPrefix(register_robot("car-2", "a", v1::ROBOT_ROLE_UNSPECIFIED),
                    grpc::StatusCode::INVALID_ARGUMENT, "role: required");
  ExpectError(register_robot("car-2", "nowhere", v1::ROBOT_ROLE_MAPPER),
              grpc::StatusCode::NOT_FOUND, "map_id: unknown map \"nowhere\"");
  ExpectError(register_robot("car-2", "", v1::ROBOT_ROLE_MAPPER),
              grpc::StatusCode::INVALID_ARGUMENT, "map_id: required");

  v1::ListRobotsResponse all;
  ASSERT_TRUE(list_robots("", &all).ok());
  ASSERT_EQ(all.robots_size(), 2);
  EXPECT_EQ(all.robots(0).robot_id(), "car-1");
  EXPECT_EQ(all.robots(0).map_id(), "a");
  EXPECT_EQ(all.robots(0).role(), v1::ROBOT_ROLE_LOCALIZE_ONLY);
  EXPECT_EQ(all.robots(0).last_durable_seq(), 0u);
  EXPECT_FALSE(all.robots(0).connected());
  EXPECT_EQ(all.robots(1).robot_id(), "planner");
  v1::ListRobotsResponse of_b;
  ASSERT_TRUE(list_robots("b", &of_b).ok());
  ASSERT_EQ(of_b.robots_size(), 1);
  EXPECT_EQ(of_b.robots(0).role(), v1::ROBOT_ROLE_VIEWER);
  v1::ListRobotsResponse unknown;
  ExpectError(list_robots("zzz", &unknown), grpc::StatusCode::NOT_FOUND,
              "map_id: unknown map \"zzz\"");

  // Registrations survive a restart; deleting a map drops its robots.
  StopServer();
  StartServer();
  all.Clear();
  ASSERT_TRUE(list_robots("", &all).ok());
  EXPECT_EQ(all.robots_size(), 2);
  {
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::DeleteMapRequest request;
    request.set_map_id("a");
    v1::DeleteMapResponse response;
    ASSERT_TRUE(admin_->DeleteMap(&context, request, &response).ok());
  }
  all.Clear();
  ASSERT_TRUE(list_robots("", &all).ok());
  ASSERT_EQ(all.robots_size(), 1);
  EXPECT_EQ(all.robots(0).robot_id(), "planner");
}

// --- GetRegion ---

TEST_F(MapServicesTest, GetRegionReturnsExactlyTheFilteredCellsInTheBox) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  const auto handle = Handle("wall");
  ASSERT_NE(handle, nullptr);
  const std::vector<mapping::CellReading> all = AllCells(handle->map());
  ASSERT_GT(all.size(), 1000u);

  v1::GetRegionRequest request;
  request.set_map_id("wall");
  *request.mutable_box_map() = Box(5.0, -2.0, -0.5, 7.0, 1.0, 1.5);
  request.mutable_filter()->set_min_reflectance(0.6f);
  request.mutable_filter()->add_types(v1::DYNAMIC_TYPE_MOVING);
  request.mutable_filter()->add_types(v1::DYNAMIC_TYPE_MOVABLE);
  v1::GetRegionResponse response;
  ASSERT_TRUE(GetRegion(request, &response).ok());
  EXPECT_EQ(response.map_version(), handle->map().version());
  EXPECT_FALSE(response.truncated());
  EXPECT_DOUBLE_EQ(response.cells().cell_size_m(), 0.2);

  std::vector<PackedCell> expected;
  for (const mapping::CellReading& r : all) {
    const Eigen::Vector3f& c = r.center_m;
    const bool inside = c.x() >= 5.0f && c.x() <= 7.0f && c.y() >= -2.0f && c.y() <= 1.0f &&
                        c.z() >= -0.5f && c.z() <= 1.5f;
    if (!inside || r.estimate.reflectance < 0.6f) continue;
    if (r.estimate.most_likely == DynamicType::kStatic) continue;
    expected.push_back({c.x(), c.y(), c.z(), r.estimate.reflectance, r.estimate.types.p_static,
                        r.estimate.types.p_movable, r.estimate.types.p_moving,
                        r.estimate.last_break_scan});
  }
  const std::vector<PackedCell> got = Decode(response.cells());
  ASSERT_GT(expected.size(), 50u);
  EXPECT_EQ(got, expected);
  bool has_movable = false, has_moving = false;
  for (const PackedCell& cell : got) {
    has_movable |= cell.p_movable > 0.5f;
    has_moving |= cell.p_moving > 0.5f;
  }
  EXPECT_TRUE(has_movable);
  EXPECT_TRUE(has_moving);

  // max_cells: the first cells of the same answer, marked truncated.
  request.set_max_cells(10);
  v1::GetRegionResponse truncated;
  ASSERT_TRUE(GetRegion(request, &truncated).ok());
  EXPECT_TRUE(truncated.truncated());
  const std::vector<PackedCell> first = Decode(truncated.cells());
  EXPECT_EQ(first, std::vector<PackedCell>(expected.begin(), expected.begin() + 10));
  request.set_max_cells(static_cast<uint32_t>(expected.size()));
  v1::GetRegionResponse exact;
  ASSERT_TRUE(GetRegion(request, &exact).ok());
  EXPECT_FALSE(exact.truncated());
  EXPECT_EQ(exact.cells().count(), expected.size());
}

// Pages: every cell of the box exactly once, in the answer's order, across pages of any size;
// a page token belongs to its request only.
TEST_F(MapServicesTest, GetRegionPagesThroughABoxWithTokens) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  for (uint32_t lod : {0u, 2u, 4u}) {
    SCOPED_TRACE(lod);
    v1::GetRegionRequest request;
    request.set_map_id("wall");
    *request.mutable_box_map() = Box(-1e9, -1e9, -1e9, 1e9, 1e9, 1e9);
    request.set_lod(lod);
    v1::GetRegionResponse whole;
    ASSERT_TRUE(GetRegion(request, &whole).ok());
    ASSERT_FALSE(whole.truncated());
    EXPECT_TRUE(whole.next_page_token().empty());
    const std::vector<PackedCell> expected = Decode(whole.cells());
    ASSERT_GT(expected.size(), 5u);
    for (uint32_t page_cells : {1u, 7u, 500u}) {
      SCOPED_TRACE(page_cells);
      request.set_max_cells(page_cells);
      request.clear_page_token();
      std::vector<PackedCell> paged;
      size_t pages = 0;
      while (true) {
        v1::GetRegionResponse page;
        ASSERT_TRUE(GetRegion(request, &page).ok());
        ++pages;
        const std::vector<PackedCell> cells = Decode(page.cells());
        EXPECT_LE(cells.size(), page_cells);
        paged.insert(paged.end(), cells.begin(), cells.end());
        EXPECT_EQ(page.truncated(), !page.next_page_token().empty());
        if (!page.truncated()) break;
        ASSERT_LT(pages, expected.size() + 2);
        request.set_page_token(page.next_page_token());
      }
      EXPECT_EQ(paged, expected);
      EXPECT_EQ(pages, (expected.size() + page_cells - 1) / page_cells);
    }
  }
  // A token of one request does not continue another.
  v1::GetRegionRequest request;
  request.set_map_id("wall");
  *request.mutable_box_map() = Box(-10, -10, -10, 10, 10, 10);
  request.set_max_cells(3);
  v1::GetRegionResponse first;
  ASSERT_TRUE(GetRegion(request, &first).ok());
  ASSERT_TRUE(first.truncated());
  request.set_page_token(first.next_page_token());
  request.set_lod(1);
  v1::GetRegionResponse refused;
  ExpectErrorPrefix(GetRegion(request, &refused), grpc::StatusCode::INVALID_ARGUMENT,
                    "page_token: belongs to another request");
  request.set_lod(0);
  request.set_page_token("garbage");
  ExpectErrorPrefix(GetRegion(request, &refused), grpc::StatusCode::INVALID_ARGUMENT, "page_token:");
}

// A type filter returns only cells with hits: free space (cells rays only passed through) has no
// dynamic type, however its uniform histogram ranks the types.
TEST_F(MapServicesTest, TypeFiltersReturnOnlyCellsWithHits) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  const auto handle = Handle("wall");
  ASSERT_NE(handle, nullptr);
  v1::GetRegionRequest request;
  request.set_map_id("wall");
  *request.mutable_box_map() = Box(-100, -100, -100, 100, 100, 100);
  v1::GetRegionResponse all;
  ASSERT_TRUE(GetRegion(request, &all).ok());
  for (int t = v1::DYNAMIC_TYPE_STATIC; t <= v1::DYNAMIC_TYPE_MOVING; ++t) request.mutable_filter()->add_types(static_cast<v1::DynamicType>(t));
  v1::GetRegionResponse typed;
  ASSERT_TRUE(GetRegion(request, &typed).ok());
  size_t hit_cells = 0, free_cells = 0;
  for (const mapping::CellReading& r : AllCells(handle->map())) {
    if (r.estimate.hits > 0.f) {
      ++hit_cells;
    } else {
      ++free_cells;
    }
  }
  ASSERT_GT(free_cells, 100u);
  ASSERT_GT(hit_cells, 50u);
  // Without a type filter: every observed cell; with all three types: exactly the hit ones.
  EXPECT_EQ(all.cells().count(), hit_cells + free_cells);
  EXPECT_EQ(typed.cells().count(), hit_cells);
}

TEST_F(MapServicesTest, GetRegionLodMergesCellsByMaxReflectanceAndSummedTypes) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  const auto handle = Handle("wall");
  ASSERT_NE(handle, nullptr);
  for (uint32_t lod : {1u, 2u}) {
    v1::GetRegionRequest request;
    request.set_map_id("wall");
    *request.mutable_box_map() = Box(-10, -10, -10, 10, 10, 10);
    request.set_lod(lod);
    v1::GetRegionResponse response;
    ASSERT_TRUE(GetRegion(request, &response).ok());
    const double edge_m = 0.2 * (1 << lod);
    EXPECT_DOUBLE_EQ(response.cells().cell_size_m(), edge_m);

    struct Group {
      float reflectance = 0.f;
      std::array<double, 3> sums{};
      uint32_t last_break = 0;
    };
    // Keyed in the answer's order (testing::RegionOrderKey), with the group's (z, y, x) last.
    std::map<std::tuple<int32_t, int32_t, int32_t, int32_t, int32_t, int32_t>, Group> groups;
    for (const mapping::CellReading& r : AllCells(handle->map())) {
      const mapping::CellIndex group{r.cell.x >> lod, r.cell.y >> lod, r.cell.z >> lod};
      Group& g = groups[testing::RegionOrderKey(group, lod)];
      g.reflectance = std::max(g.reflectance, r.estimate.reflectance);
      g.sums[0] += static_cast<double>(r.estimate.types.p_static);
      g.sums[1] += static_cast<double>(r.estimate.types.p_movable);
      g.sums[2] += static_cast<double>(r.estimate.types.p_moving);
      g.last_break = std::max(g.last_break, r.estimate.last_break_scan);
    }
    const std::vector<PackedCell> got = Decode(response.cells());
    ASSERT_EQ(got.size(), groups.size());
    size_t i = 0;
    for (const auto& [key, g] : groups) {
      const int32_t z = std::get<3>(key), y = std::get<4>(key), x = std::get<5>(key);
      const PackedCell& cell = got[i++];
      EXPECT_NEAR(cell.center_x_m, (x + 0.5) * edge_m, 1e-4);
      EXPECT_NEAR(cell.center_y_m, (y + 0.5) * edge_m, 1e-4);
      EXPECT_NEAR(cell.center_z_m, (z + 0.5) * edge_m, 1e-4);
      EXPECT_EQ(cell.reflectance, g.reflectance);
      const double total = g.sums[0] + g.sums[1] + g.sums[2];
      EXPECT_NEAR(cell.p_static, g.sums[0] / total, 1e-5);
      EXPECT_NEAR(cell.p_movable, g.sums[1] / total, 1e-5);
      EXPECT_NEAR(cell.p_moving, g.sums[2] / total, 1e-5);
      EXPECT_EQ(cell.last_break_scan, g.last_break);
    }
  }
}

TEST_F(MapServicesTest, GetRegionRejectsBadRequestsNamingTheField) {
  ASSERT_TRUE(CreateMap("m").ok());
  v1::GetRegionRequest request;
  request.set_map_id("m");
  v1::GetRegionResponse response;
  ExpectError(GetRegion(request, &response), grpc::StatusCode::INVALID_ARGUMENT, "box_map: required");
  *request.mutable_box_map() = Box(2, 0, 0, 1, 1, 1);
  ExpectError(GetRegion(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "box_map.max_m.x: must exceed min_m.x (got 1 <= 2)");
  *request.mutable_box_map() = Box(0, 0, 0, 1, 1, 0);
  ExpectError(GetRegion(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "box_map.max_m.z: must exceed min_m.z (got 0 <= 0)");
  *request.mutable_box_map() = Box(0, std::nan(""), 0, 1, 1, 1);
  ExpectError(GetRegion(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "box_map.min_m.y: must be finite");
  *request.mutable_box_map() = Box(0, 0, 0, 1, 1, 1);
  request.set_lod(9);
  ExpectError(GetRegion(request, &response), grpc::StatusCode::INVALID_ARGUMENT, "lod: at most 8, got 9");
  request.set_lod(0);
  request.mutable_filter()->set_min_reflectance(1.5f);
  ExpectErrorPrefix(GetRegion(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
                    "filter.min_reflectance: must lie in [0, 1]");
  request.mutable_filter()->set_min_reflectance(0.f);
  request.mutable_filter()->add_types(v1::DYNAMIC_TYPE_STATIC);
  request.mutable_filter()->add_types(v1::DYNAMIC_TYPE_UNSPECIFIED);
  ExpectErrorPrefix(GetRegion(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
                    "filter.types[1]: must be DYNAMIC_TYPE_STATIC");
  request.mutable_filter()->clear_types();
  request.set_map_id("other");
  ExpectError(GetRegion(request, &response), grpc::StatusCode::NOT_FOUND, "map_id: unknown map \"other\"");
  // A huge box is clamped to the map, not an error; an empty map has no cells.
  request.set_map_id("m");
  *request.mutable_box_map() = Box(-1e300, -1e300, -1e300, 1e300, 1e300, 1e300);
  ASSERT_TRUE(GetRegion(request, &response).ok());
  EXPECT_EQ(response.cells().count(), 0u);
}

// --- GetCostmap ---

// A grid above limits.max_costmap_cells (2^20 by default) comes in bands of whole rows that
// stack into the grid: each band is a costmap of its own rows, the last one not truncated.
TEST_F(MapServicesTest, GetCostmapAnswersALargeGridInBandsOfRows) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  v1::GetCostmapRequest small;
  small.set_map_id("wall");
  small.mutable_box_map()->mutable_min_m()->set_x(-20);
  small.mutable_box_map()->mutable_min_m()->set_y(-20);
  small.mutable_box_map()->mutable_max_m()->set_x(20);
  small.mutable_box_map()->mutable_max_m()->set_y(20);
  small.set_z_min_m(-2);
  small.set_z_max_m(2);
  v1::GetCostmapResponse reference;
  ASSERT_TRUE(GetCostmap(small, &reference).ok());
  ASSERT_EQ(reference.width(), 200u);
  ASSERT_EQ(reference.height(), 200u);
  EXPECT_FALSE(reference.truncated());
  // The same rows, 6000 columns wide: 1.2 M cells, two bands of at most 2^20.
  v1::GetCostmapRequest wide = small;
  wide.mutable_box_map()->mutable_min_m()->set_x(-600);
  wide.mutable_box_map()->mutable_max_m()->set_x(600);
  std::string occupancy, dominant;
  uint32_t rows = 0, bands = 0;
  while (true) {
    v1::GetCostmapResponse band;
    ASSERT_TRUE(GetCostmap(wide, &band).ok());
    ++bands;
    ASSERT_EQ(band.width(), 6000u);
    EXPECT_EQ(band.total_height(), 200u);
    EXPECT_EQ(band.first_row(), rows);
    EXPECT_LE(static_cast<size_t>(band.width()) * band.height(), size_t{1} << 20);
    EXPECT_DOUBLE_EQ(band.origin_map_m().y(), -20.0 + 0.2 * rows);
    occupancy += band.occupancy();
    dominant += band.dominant_type();
    rows += band.height();
    if (!band.truncated()) break;
    ASSERT_LT(bands, 10u);
    wide.set_page_token(band.next_page_token());
  }
  EXPECT_EQ(bands, 2u);
  ASSERT_EQ(rows, 200u);
  // Columns 2900..3099 of the wide grid are the 200 columns of the reference.
  for (uint32_t j = 0; j < 200; ++j) {
    EXPECT_EQ(occupancy.substr(j * 6000 + 2900, 200), reference.occupancy().substr(j * 200, 200)) << "row " << j;
    EXPECT_EQ(dominant.substr(j * 6000 + 2900, 200), reference.dominant_type().substr(j * 200, 200)) << "row " << j;
  }
  // A row wider than the limit cannot be banded: refused, naming the box.
  v1::GetCostmapRequest too_wide = small;
  too_wide.mutable_box_map()->mutable_min_m()->set_x(-1e6);
  too_wide.mutable_box_map()->mutable_max_m()->set_x(1e6);
  v1::GetCostmapResponse refused;
  ExpectErrorPrefix(GetCostmap(too_wide, &refused), grpc::StatusCode::INVALID_ARGUMENT, "box_map: a row of");
}

TEST_F(MapServicesTest, GetCostmapMatchesABruteForceGrid) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  const auto handle = Handle("wall");
  ASSERT_NE(handle, nullptr);
  v1::GetCostmapRequest request;
  request.set_map_id("wall");
  request.mutable_box_map()->mutable_min_m()->set_x(-1.0);
  request.mutable_box_map()->mutable_min_m()->set_y(-3.3);
  request.mutable_box_map()->mutable_max_m()->set_x(7.5);
  request.mutable_box_map()->mutable_max_m()->set_y(3.1);
  request.set_z_min_m(-0.4);
  request.set_z_max_m(1.2);
  request.set_resolution_m(0.5);
  v1::GetCostmapResponse response;
  ASSERT_TRUE(GetCostmap(request, &response).ok());
  ASSERT_EQ(response.width(), 17u);   // 8.5 / 0.5
  ASSERT_EQ(response.height(), 13u);  // 6.4 / 0.5, rounded up
  EXPECT_DOUBLE_EQ(response.resolution_m(), 0.5);
  EXPECT_DOUBLE_EQ(response.origin_map_m().x(), -1.0);
  EXPECT_DOUBLE_EQ(response.origin_map_m().y(), -3.3);
  ASSERT_EQ(response.occupancy().size(), 17u * 13u);
  ASSERT_EQ(response.dominant_type().size(), 17u * 13u);

  std::vector<float> max_reflectance(17 * 13, -1.f);
  std::vector<std::array<double, 3>> sums(17 * 13);
  std::vector<bool> occupied(17 * 13, false);
  for (const mapping::CellReading& r : AllCells(handle->map())) {
    const double x = static_cast<double>(r.center_m.x()), y = static_cast<double>(r.center_m.y()),
                 z = static_cast<double>(r.center_m.z());
    if (z < -0.4 || z > 1.2) continue;
    const int i = static_cast<int>(std::floor((x + 1.0) / 0.5));
    const int j = static_cast<int>(std::floor((y + 3.3) / 0.5));
    if (i < 0 || i >= 17 || j < 0 || j >= 13) continue;
    const size_t c = static_cast<size_t>(j * 17 + i);
    max_reflectance[c] = std::max(max_reflectance[c], r.estimate.reflectance);
    if (r.estimate.reflectance >= 0.5f) {
      occupied[c] = true;
      sums[c][0] += static_cast<double>(r.estimate.types.p_static);
      sums[c][1] += static_cast<double>(r.estimate.types.p_movable);
      sums[c][2] += static_cast<double>(r.estimate.types.p_moving);
    }
  }
  size_t known = 0, occupied_columns = 0;
  std::set<int> types_seen;
  for (size_t c = 0; c < max_reflectance.size(); ++c) {
    const auto occupancy = static_cast<uint8_t>(response.occupancy()[c]);
    const auto dominant = static_cast<uint8_t>(response.dominant_type()[c]);
    if (max_reflectance[c] < 0.f) {
      EXPECT_EQ(occupancy, 255) << c;
      EXPECT_EQ(dominant, 0) << c;
      continue;
    }
    ++known;
    EXPECT_EQ(occupancy, std::lround(100.0 * static_cast<double>(max_reflectance[c]))) << c;
    if (!occupied[c]) {
      EXPECT_EQ(dominant, 0) << c;
      continue;
    }
    ++occupied_columns;
    const auto best = std::max_element(sums[c].begin(), sums[c].end()) - sums[c].begin();
    EXPECT_EQ(dominant, 1 + best) << c;
    types_seen.insert(dominant);
  }
  EXPECT_GT(known, 50u);
  EXPECT_GT(occupied_columns, 5u);
  EXPECT_GE(types_seen.size(), 2u) << "the wall has static/movable and moving halves";

  // Errors name the field.
  request.set_resolution_m(0.1);
  ExpectErrorPrefix(GetCostmap(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
                    "resolution_m: must be 0 (the voxel size) or at least the map's voxel size 0.2 m");
  request.set_resolution_m(0);
  request.set_z_max_m(-1);
  ExpectError(GetCostmap(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "z_max_m: must be at least z_min_m (got -1 < -0.4)");
  request.set_z_max_m(1);
  request.mutable_box_map()->mutable_max_m()->set_y(-4);
  ExpectError(GetCostmap(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "box_map.max_m.y: must exceed min_m.y (got -4 <= -3.3)");
  request.clear_box_map();
  ExpectError(GetCostmap(request, &response), grpc::StatusCode::INVALID_ARGUMENT, "box_map: required");
  request.mutable_box_map()->mutable_max_m()->set_x(1e6);
  request.mutable_box_map()->mutable_max_m()->set_y(1e6);
  // A grid that large comes in bands of rows, but not even one row of it fits an answer.
  ExpectErrorPrefix(GetCostmap(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
                    "box_map: a row of");
  request.set_map_id("none");
  ExpectError(GetCostmap(request, &response), grpc::StatusCode::NOT_FOUND, "map_id: unknown map \"none\"");
}

// --- StreamChanges ---

// The blocks changed after `since` in `map`, with their versions.
std::map<std::tuple<int, int, int>, uint64_t> ChangedBlocks(const MapHandle& map, uint64_t since) {
  std::map<std::tuple<int, int, int>, uint64_t> keys;
  for (const auto& [coord, version] : map.map().BlocksChangedSince(since)) keys[{coord.x, coord.y, coord.z}] = version;
  return keys;
}

TEST_F(MapServicesTest, StreamChangesDeliversEveryBlockChangedSinceThenALiveChange) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  const auto handle = Handle("wall");
  ASSERT_NE(handle, nullptr);
  const uint64_t since = 1;
  const std::map<std::tuple<int, int, int>, uint64_t> expected = ChangedBlocks(*handle, since);
  ASSERT_FALSE(expected.empty());

  grpc::ClientContext context;
  SetDeadline(&context);
  v1::StreamChangesRequest request;
  request.set_map_id("wall");
  request.set_since_version(since);
  auto reader = maps_->StreamChanges(&context, request);
  std::map<std::tuple<int, int, int>, uint64_t> caught_up;
  uint64_t last_version = 0;
  v1::BlockChange change;
  while (caught_up.size() < expected.size() && reader->Read(&change)) {
    EXPECT_GE(change.version(), last_version) << "catch-up in increasing version";
    last_version = change.version();
    caught_up[{change.key().bx(), change.key().by(), change.key().bz()}] = change.version();
    // The cells are the block's current cells at full resolution.
    const std::vector<PackedCell> cells = Decode(change.cells());
    EXPECT_DOUBLE_EQ(change.cells().cell_size_m(), 0.2);
    for (const PackedCell& cell : cells) {
      const auto index = handle->map().CellOfPoint(
          {cell.center_x_m, cell.center_y_m, cell.center_z_m});
      const auto block = mapping::BlockOfCell(index);
      EXPECT_EQ(block.x, change.key().bx());
      EXPECT_EQ(block.y, change.key().by());
      EXPECT_EQ(block.z, change.key().bz());
      const auto estimate = handle->map().ReadCell(index);
      ASSERT_TRUE(estimate.has_value());
      EXPECT_EQ(cell.reflectance, estimate->reflectance);
    }
  }
  EXPECT_EQ(caught_up, expected);

  // A live change: a scan seen from elsewhere touches new blocks at version 3.
  const auto stats = IntegrateReported(
      server_->runtime(), "wall", WallScan({0, 10, 0}, DynamicType::kStatic, DynamicType::kStatic).Input());
  ASSERT_EQ(stats.version, 3u);
  std::set<std::tuple<int, int, int>> live_expected;
  for (const auto& [coord, version] : handle->map().BlocksChangedSince(2)) {
    live_expected.insert({coord.x, coord.y, coord.z});
  }
  std::set<std::tuple<int, int, int>> live;
  while (live.size() < live_expected.size() && reader->Read(&change)) {
    EXPECT_EQ(change.version(), 3u);
    live.insert({change.key().bx(), change.key().by(), change.key().bz()});
  }
  EXPECT_EQ(live, live_expected);
  context.TryCancel();
  while (reader->Read(&change)) {
  }
  EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::CANCELLED);
}

// CHANGE_CONTENT_KEYS_ONLY: the same blocks and versions, without cells; an unknown content is
// INVALID_ARGUMENT naming `content`.
TEST_F(MapServicesTest, StreamChangesWithKeysOnlyListsTheSameBlocksWithoutCells) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  const auto handle = Handle("wall");
  ASSERT_NE(handle, nullptr);
  const std::map<std::tuple<int, int, int>, uint64_t> expected = ChangedBlocks(*handle, 0);
  ASSERT_FALSE(expected.empty());
  grpc::ClientContext context;
  SetDeadline(&context);
  v1::StreamChangesRequest request;
  request.set_map_id("wall");
  request.set_content(v1::CHANGE_CONTENT_KEYS_ONLY);
  auto reader = maps_->StreamChanges(&context, request);
  std::map<std::tuple<int, int, int>, uint64_t> keys;
  v1::BlockChange change;
  while (keys.size() < expected.size() && reader->Read(&change)) {
    EXPECT_FALSE(change.has_cells());
    keys[{change.key().bx(), change.key().by(), change.key().bz()}] = change.version();
  }
  EXPECT_EQ(keys, expected);
  context.TryCancel();
  while (reader->Read(&change)) {
  }
  reader->Finish();

  grpc::ClientContext bad_context;
  SetDeadline(&bad_context);
  request.set_content(static_cast<v1::ChangeContent>(7));
  auto bad = maps_->StreamChanges(&bad_context, request);
  EXPECT_FALSE(bad->Read(&change));
  ExpectError(bad->Finish(), grpc::StatusCode::INVALID_ARGUMENT,
              "content: one of CHANGE_CONTENT_CELLS, CHANGE_CONTENT_KEYS_ONLY (got 7)");
}

TEST_F(MapServicesTest, StreamChangesEndsAtShutdownAndRejectsUnknownMaps) {
  ASSERT_TRUE(CreateMap("m").ok());
  {
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::StreamChangesRequest request;
    request.set_map_id("missing");
    auto reader = maps_->StreamChanges(&context, request);
    v1::BlockChange change;
    EXPECT_FALSE(reader->Read(&change));
    ExpectError(reader->Finish(), grpc::StatusCode::NOT_FOUND, "map_id: unknown map \"missing\"");
  }
  grpc::ClientContext context;
  SetDeadline(&context);
  v1::StreamChangesRequest request;
  request.set_map_id("m");
  auto reader = maps_->StreamChanges(&context, request);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const auto started = std::chrono::steady_clock::now();
  server_->Shutdown();
  EXPECT_LT(std::chrono::steady_clock::now() - started, std::chrono::milliseconds(900))
      << "a change stream must not hold up shutdown for the grace period";
  v1::BlockChange change;
  EXPECT_FALSE(reader->Read(&change));
  EXPECT_TRUE(reader->Finish().ok());
}

// --- ExportMap ---

TEST_F(MapServicesTest, ExportMapStreamsABinaryOctreeThatOctomapReads) {
  ASSERT_NO_FATAL_FAILURE(BuildWallMap());
  const auto handle = Handle("wall");
  ASSERT_NE(handle, nullptr);
  grpc::ClientContext context;
  SetDeadline(&context);
  v1::ExportMapRequest request;
  request.set_map_id("wall");
  request.set_format(v1::EXPORT_FORMAT_OCTOMAP_BT);
  auto reader = maps_->ExportMap(&context, request);
  std::string file;
  v1::ExportChunk chunk;
  size_t chunks = 0;
  while (reader->Read(&chunk)) {
    EXPECT_LE(chunk.data().size(), size_t{1} << 20);
    EXPECT_EQ(chunk.map_version(), handle->map().version());
    file += chunk.data();
    ++chunks;
  }
  ASSERT_TRUE(reader->Finish().ok());
  ASSERT_GE(chunks, 1u);
  std::istringstream stream(file);
  octomap::OcTree tree(0.1);
  ASSERT_TRUE(tree.readBinary(stream));
  EXPECT_DOUBLE_EQ(tree.getResolution(), 0.2);
  EXPECT_GT(tree.getNumLeafNodes(), 10u);
  // A wall cell is occupied in the tree.
  size_t occupied_checked = 0;
  for (const mapping::CellReading& r : AllCells(handle->map())) {
    if (r.estimate.reflectance < 0.5f) continue;
    octomap::OcTreeNode* node = tree.search(static_cast<double>(r.center_m.x()),
                                            static_cast<double>(r.center_m.y()),
                                            static_cast<double>(r.center_m.z()));
    ASSERT_NE(node, nullptr);
    EXPECT_TRUE(tree.isNodeOccupied(node));
    if (++occupied_checked == 20) break;
  }
  EXPECT_EQ(occupied_checked, 20u);

  grpc::ClientContext bad_context;
  SetDeadline(&bad_context);
  request.set_format(v1::EXPORT_FORMAT_UNSPECIFIED);
  auto bad = maps_->ExportMap(&bad_context, request);
  EXPECT_FALSE(bad->Read(&chunk));
  ExpectErrorPrefix(bad->Finish(), grpc::StatusCode::INVALID_ARGUMENT, "format: required");
}

// --- Persistence through the server ---

TEST_F(MapServicesTest, RealScansAreServedUnchangedAfterARestart) {
  ASSERT_TRUE(CreateMap("kitti00").ok());
  for (const auto& frame : testing::KittiFrames(3)) {
    IntegrateReported(server_->runtime(), "kitti00", testing::InputOf(frame));
  }
  v1::GetRegionRequest request;
  request.set_map_id("kitti00");
  *request.mutable_box_map() = Box(-30, -30, -5, 30, 30, 5);
  v1::GetRegionResponse before;
  const grpc::Status status = GetRegion(request, &before);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_GT(before.cells().count(), 5000u);

  StopServer();  // flushes
  StartServer();
  v1::GetRegionResponse after;
  ASSERT_TRUE(GetRegion(request, &after).ok());
  EXPECT_EQ(after.map_version(), before.map_version());
  EXPECT_EQ(after.cells().count(), before.cells().count());
  EXPECT_TRUE(after.cells().data() == before.cells().data()) << "cells differ after restart";
}

}  // namespace
}  // namespace mapserver

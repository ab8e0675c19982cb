// MapClient's typed calls against the fake server over loopback: decoding of packed cells and
// costmaps, admin calls, streams, export to a file, token and error propagation.

#include "client/map_client.h"

#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include "common/packed_cells.h"
#include "tests/client/fake_map_server.h"
#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

using clienttest::FakeMapServer;

struct Fixture {
  std::unique_ptr<FakeMapServer> fake;
  std::optional<MapClient> client;
};

Fixture Start(const std::string& token = "") {
  Fixture f;
  auto fake = FakeMapServer::Start();
  EXPECT_TRUE(fake.ok()) << fake.status().ToString();
  f.fake = std::move(*fake);
  ClientOptions options;
  options.token = token;
  options.timeout_s = 5.0;
  auto client = MapClient::Connect(f.fake->target(), options);
  EXPECT_TRUE(client.ok()) << client.status().ToString();
  f.client.emplace(std::move(*client));
  return f;
}

// The record of the layout written byte by byte, independently of the encoder.
std::string HandWrittenRecord() {
  // 1.0f = 0x3f800000, -2.0f = 0xc0000000, 0.5f = 0x3f000000, 0.25f = 0x3e800000,
  // 0.75f = 0x3f400000, 0.0f, 0.125f = 0x3e000000; last_break_scan 0x01020304.
  const unsigned char bytes[32] = {0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0xc0,
                                   0x00, 0x00, 0x00, 0x3f, 0x00, 0x00, 0x80, 0x3e,
                                   0x00, 0x00, 0x40, 0x3f, 0x00, 0x00, 0x00, 0x00,
                                   0x00, 0x00, 0x00, 0x3e, 0x04, 0x03, 0x02, 0x01};
  return std::string(reinterpret_cast<const char*>(bytes), 32);
}

PackedCell HandWrittenCell() {
  return {1.0f, -2.0f, 0.5f, 0.25f, 0.75f, 0.0f, 0.125f, 0x01020304u};
}

TEST(PackedCellsTest, LayoutIsTheDocumentedLittleEndianRecord) {
  EXPECT_EQ(EncodePackedCells({HandWrittenCell()}), HandWrittenRecord());
  auto cells = DecodePackedCells(HandWrittenRecord(), 1);
  ASSERT_TRUE(cells.ok()) << cells.status().ToString();
  ASSERT_EQ(cells->size(), 1u);
  EXPECT_EQ((*cells)[0], HandWrittenCell());
}

TEST(PackedCellsTest, SizeMismatchIsDataLoss) {
  const std::string two = HandWrittenRecord() + HandWrittenRecord();
  EXPECT_EQ(DecodePackedCells(two, 3).status().code(), StatusCode::kDataLoss);
  EXPECT_EQ(DecodePackedCells(two.substr(0, 63), 2).status().code(), StatusCode::kDataLoss);
  auto huge = DecodePackedCells(two, uint64_t{1} << 60);
  EXPECT_EQ(huge.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(huge.status().message().find("got 64"), std::string::npos);
}

TEST(MapClientTest, GetRegionDecodesTheCellsAndSendsTheQuery) {
  Fixture f = Start("tok");
  v1::GetRegionResponse response;
  response.set_map_version(42);
  response.set_truncated(true);
  response.mutable_cells()->set_count(2);
  response.mutable_cells()->set_cell_size_m(0.4);
  PackedCell second{10.f, 20.f, 30.f, 1.f, 0.f, 0.f, 1.f, 7u};
  response.mutable_cells()->set_data(HandWrittenRecord() + EncodePackedCells({second}));
  f.fake->SetRegionResponse(response);

  RegionQuery query;
  query.map_id = "m1";
  query.box_map = {-1, -2, -3, 4, 5, 6};
  query.lod = 1;
  query.min_reflectance = 0.5f;
  query.types = {DynamicType::kStatic, DynamicType::kMoving};
  query.max_cells = 99;
  auto region = f.client->GetRegion(query);
  ASSERT_TRUE(region.ok()) << region.status().ToString();
  EXPECT_EQ(region->map_version, 42u);
  EXPECT_TRUE(region->truncated);
  EXPECT_DOUBLE_EQ(region->cell_size_m, 0.4);
  ASSERT_EQ(region->cells.size(), 2u);
  EXPECT_EQ(region->cells[0], HandWrittenCell());
  EXPECT_EQ(region->cells[1], second);

  const v1::GetRegionRequest sent = f.fake->last_region_request();
  EXPECT_EQ(sent.map_id(), "m1");
  EXPECT_DOUBLE_EQ(sent.box_map().min_m().y(), -2.0);
  EXPECT_DOUBLE_EQ(sent.box_map().max_m().z(), 6.0);
  EXPECT_EQ(sent.lod(), 1u);
  EXPECT_FLOAT_EQ(sent.filter().min_reflectance(), 0.5f);
  ASSERT_EQ(sent.filter().types_size(), 2);
  EXPECT_EQ(sent.filter().types(0), v1::DYNAMIC_TYPE_STATIC);
  EXPECT_EQ(sent.filter().types(1), v1::DYNAMIC_TYPE_MOVING);
  EXPECT_EQ(sent.max_cells(), 99u);
  EXPECT_EQ(f.fake->last_authorization(), "Bearer tok");
}

TEST(MapClientTest, GetRegionWithInconsistentCellsIsDataLoss) {
  Fixture f = Start();
  v1::GetRegionResponse response;
  response.mutable_cells()->set_count(2);
  response.mutable_cells()->set_data(HandWrittenRecord());
  f.fake->SetRegionResponse(response);
  RegionQuery query;
  query.map_id = "m1";
  auto region = f.client->GetRegion(query);
  EXPECT_EQ(region.status().code(), StatusCode::kDataLoss) << region.status().ToString();
}

TEST(MapClientTest, ServerErrorsKeepCodeAndMessage) {
  Fixture f = Start();
  RegionQuery query;
  query.map_id = "missing";
  auto region = f.client->GetRegion(query);
  EXPECT_EQ(region.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(region.status().message(), "map 'missing'");
  auto pose = f.client->GetPose("nobody");
  EXPECT_EQ(pose.status().code(), StatusCode::kNotFound);
  EXPECT_NE(pose.status().message().find("nobody"), std::string::npos);
}

TEST(MapClientTest, GetCostmapDecodesTheGrid) {
  Fixture f = Start();
  v1::GetCostmapResponse response;
  response.set_map_version(5);
  response.mutable_origin_map_m()->set_x(-10.0);
  response.mutable_origin_map_m()->set_y(20.0);
  response.set_resolution_m(0.5);
  response.set_width(3);
  response.set_height(2);
  response.set_occupancy(std::string{0, 50, 100, '\xff', 10, 0});
  response.set_dominant_type(std::string{0, 1, 3, 0, 2, 0});
  f.fake->SetCostmapResponse(response);
  CostmapQuery query;
  query.map_id = "m1";
  query.min_x_m = -10;
  query.max_x_m = -8.5;
  query.min_y_m = 20;
  query.max_y_m = 21;
  query.z_min_m = 0.1;
  query.z_max_m = 2.0;
  auto costmap = f.client->GetCostmap(query);
  ASSERT_TRUE(costmap.ok()) << costmap.status().ToString();
  EXPECT_EQ(costmap->width, 3u);
  EXPECT_EQ(costmap->height, 2u);
  EXPECT_DOUBLE_EQ(costmap->origin_x_m, -10.0);
  EXPECT_DOUBLE_EQ(costmap->origin_y_m, 20.0);
  EXPECT_EQ(costmap->occupancy, (std::vector<uint8_t>{0, 50, 100, 255, 10, 0}));
  EXPECT_EQ(costmap->dominant_type, (std::vector<uint8_t>{0, 1, 3, 0, 2, 0}));
  EXPECT_DOUBLE_EQ(f.fake->last_costmap_request().z_max_m(), 2.0);

  response.set_occupancy(std::string{0, 1});
  f.fake->SetCostmapResponse(response);
  EXPECT_EQ(f.client->GetCostmap(query).status().code(), StatusCode::kInternal);
}

TEST(MapClientTest, AdminCallsRoundTrip) {
  Fixture f = Start();
  MapSpec spec;
  spec.map_id = "city";
  spec.origin = Geodetic{48.1, 11.5, 520.0};
  spec.voxel_size_m = 0.1;
  auto created = f.client->CreateMap(spec);
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  EXPECT_EQ(created->map_id, "city");
  EXPECT_DOUBLE_EQ(created->origin->lat_deg, 48.1);
  EXPECT_DOUBLE_EQ(created->voxel_size_m, 0.1);
  EXPECT_DOUBLE_EQ(created->max_range_m, 80.0);
  EXPECT_EQ(f.client->CreateMap(spec).status().code(), StatusCode::kAlreadyExists);

  auto token = f.client->RegisterRobot("car1", "city", RobotRole::kMapper);
  ASSERT_TRUE(token.ok()) << token.status().ToString();
  EXPECT_EQ(*token, "token-car1");
  EXPECT_EQ(f.client->RegisterRobot("car1", "nowhere", RobotRole::kMapper).status().code(),
            StatusCode::kNotFound);
  auto robots = f.client->ListRobots("city");
  ASSERT_TRUE(robots.ok()) << robots.status().ToString();
  ASSERT_EQ(robots->size(), 1u);
  EXPECT_EQ((*robots)[0].robot_id, "car1");
  EXPECT_EQ((*robots)[0].role, RobotRole::kMapper);

  auto maps = f.client->ListMaps();
  ASSERT_TRUE(maps.ok());
  ASSERT_EQ(maps->size(), 1u);
  EXPECT_TRUE(f.client->DeleteMap("city").ok());
  const Status again = f.client->DeleteMap("city");
  EXPECT_EQ(again.code(), StatusCode::kNotFound);
  EXPECT_NE(again.message().find("city"), std::string::npos);
}

TEST(MapClientTest, StreamChangesDeliversChangesAfterTheVersionUntilTheCallbackStops) {
  Fixture f = Start();
  std::vector<v1::BlockChange> changes(3);
  for (int i = 0; i < 3; ++i) {
    changes[static_cast<size_t>(i)].mutable_key()->set_bx(i);
    changes[static_cast<size_t>(i)].mutable_key()->set_bz(-i);
    changes[static_cast<size_t>(i)].set_version(static_cast<uint64_t>(10 + i));
    changes[static_cast<size_t>(i)].mutable_cells()->set_count(1);
    changes[static_cast<size_t>(i)].mutable_cells()->set_data(HandWrittenRecord());
  }
  f.fake->SetChanges(changes);
  std::vector<BlockChange> seen;
  const Status status = f.client->StreamChanges("m1", 10, [&](const BlockChange& change) {
    seen.push_back(change);
    return seen.size() < 2;
  });
  ASSERT_TRUE(status.ok()) << status.ToString();
  ASSERT_EQ(seen.size(), 2u);
  EXPECT_EQ(seen[0].version, 11u);
  EXPECT_EQ(seen[0].bx, 1);
  EXPECT_EQ(seen[0].bz, -1);
  EXPECT_EQ(seen[1].version, 12u);
  ASSERT_EQ(seen[1].cells.size(), 1u);
  EXPECT_EQ(seen[1].cells[0], HandWrittenCell());
}

TEST(MapClientTest, ExportMapWritesTheConcatenatedChunks) {
  Fixture f = Start();
  std::string bytes;
  for (int i = 0; i < 3500; ++i) bytes.push_back(static_cast<char>(i * 7));
  f.fake->SetExport(bytes, 9);
  testdata::TempDir temp;
  const std::string out = temp.File("map.bt");
  auto result = f.client->ExportMap("m1", ExportFormat::kOctomapBt, out);
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_EQ(result->bytes_written, bytes.size());
  EXPECT_EQ(result->map_version, 9u);
  auto written = testdata::ReadFile(out);
  ASSERT_TRUE(written.ok());
  EXPECT_EQ(*written, bytes);

  auto unwritable = f.client->ExportMap("m1", ExportFormat::kPly, temp.File("no/such/dir/x.ply"));
  EXPECT_EQ(unwritable.status().code(), StatusCode::kUnavailable);
}

TEST(MapClientTest, UnreachableServerIsUnavailable) {
  ClientOptions options;
  options.timeout_s = 2.0;
  // Port 1 on loopback: nothing listens there in a test environment.
  auto client = MapClient::Connect("127.0.0.1:1", options);
  ASSERT_TRUE(client.ok());
  auto maps = client->ListMaps();
  EXPECT_EQ(maps.status().code(), StatusCode::kUnavailable) << maps.status().ToString();
}

}  // namespace
}  // namespace mapserver

// The road network in the real server (issue 6 wiring), over real loopback gRPC and HTTP: a map
// created with the real Karlsruhe OSM extract plans routes (gRPC PlanRoute and HTTP /route agree),
// serves its roads as GeoJSON, and localizes the real kitti00-semantic-mini scans sent without a
// pose (odometry + the real OXTS GNSS fix only) with the particle filter: LOCALIZED poses with a
// covariance and latitude/longitude near the fix.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "client/ingest_session.h"
#include "client/map_client.h"
#include "client/replay_source.h"
#include "mapserver/v1/planning.grpc.pb.h"
#include "readers/kitti_oxts.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

// After the Eigen-using headers (resolv.h's `_res` macro).
#include <httplib.h>
#include <nlohmann/json.hpp>

namespace mapserver::integration {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

namespace v1 = ::mapserver::v1;
using nlohmann::json;

std::string OsmPath() { return testdata::DataPath("osm/OSM_2011_09_30_drive_0028_small.xml"); }
std::string OxtsDir() { return testdata::DataPath("gps/kitti_raw_oxts/2011_10_03_drive_0027_oxts"); }

// Distance of two lat/lon points [m] (equirectangular; fine at a few hundred metres).
double GroundDistanceM(double lat1, double lon1, double lat2, double lon2) {
  constexpr double kEarthRadiusM = 6371000.0;
  const double to_rad = M_PI / 180.0;
  const double x = (lon2 - lon1) * to_rad * std::cos(0.5 * (lat1 + lat2) * to_rad);
  const double y = (lat2 - lat1) * to_rad;
  return kEarthRadiusM * std::hypot(x, y);
}

class OsmServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto oxts = readers::ReadKittiOxtsDir(OxtsDir());
    ASSERT_TRUE(oxts.ok()) << oxts.status().ToString();
    oxts_ = std::move(*oxts);
    auto server = ServerProcess::Start(temp_.path(), TestServerConfig(temp_.File("data")));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    auto admin = MapClient::Connect(server_->grpc_target(), WithToken(kTestAdminToken));
    ASSERT_TRUE(admin.ok());
    admin_ = std::make_unique<MapClient>(std::move(*admin));
    MapSpec spec;
    spec.map_id = "karlsruhe";
    spec.origin = Geodetic{oxts_[0].lat_deg, oxts_[0].lon_deg, oxts_[0].alt_m};
    spec.osm_path = OsmPath();
    auto created = admin_->CreateMap(spec);
    ASSERT_TRUE(created.ok()) << created.status().ToString();
    EXPECT_TRUE(created->has_road_network);
    MapSpec plain;
    plain.map_id = "no-roads";
    plain.origin = spec.origin;
    ASSERT_TRUE(admin_->CreateMap(plain).ok());
    channel_ = grpc::CreateChannel(server_->grpc_target(), grpc::InsecureChannelCredentials());
  }
  void TearDown() override {
    if (server_ != nullptr) server_->process().Kill();
  }

  grpc::Status PlanRoute(const v1::PlanRouteRequest& request, v1::PlanRouteResponse* response) {
    auto stub = v1::PlanningService::NewStub(channel_);
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    context.AddMetadata("authorization", std::string("Bearer ") + kTestViewerToken);
    return stub->PlanRoute(&context, request, response);
  }

  json GetJson(const std::string& path, int expected_status = 200) {
    httplib::Client http("127.0.0.1", server_->http_port());
    http.set_read_timeout(30, 0);
    auto res = http.Get(path.c_str(), {{"Authorization", std::string("Bearer ") + kTestViewerToken}});
    EXPECT_TRUE(res) << path;
    if (!res) return {};
    EXPECT_EQ(res->status, expected_status) << path << ": " << res->body;
    return json::parse(res->body, nullptr, false);
  }

  testdata::TempDir temp_;
  std::vector<readers::OxtsRecord> oxts_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<MapClient> admin_;
  std::shared_ptr<grpc::Channel> channel_;
};

TEST_F(OsmServerTest, RoutesOverGrpcAndHttpAgreeAndFollowTheRoads) {
  // Two points on vehicle roads, taken from the served network: the ends of two far-apart ways.
  const json roads = GetJson("/api/v1/maps/karlsruhe/roads.geojson?frame=map");
  ASSERT_EQ(roads["type"], "FeatureCollection");
  EXPECT_EQ(roads["attribution"], "© OpenStreetMap contributors");
  std::vector<std::array<double, 2>> vehicle_points;
  for (const json& f : roads["features"]) {
    if (f["properties"]["layer"] == "vehicle") {
      vehicle_points.push_back({f["geometry"]["coordinates"][0][0].get<double>(),
                                f["geometry"]["coordinates"][0][1].get<double>()});
    }
  }
  ASSERT_GT(vehicle_points.size(), 100u);
  // Way ends 300..500 m from the map origin (inside the extract, near the drive).
  std::vector<std::array<double, 2>> candidates;
  for (const auto& p : vehicle_points) {
    const double d = std::hypot(p[0], p[1]);
    if (d > 300 && d < 500) candidates.push_back(p);
  }
  ASSERT_GE(candidates.size(), 2u);
  // The same network in lon/lat.
  const json wgs84 = GetJson("/api/v1/maps/karlsruhe/roads.geojson");
  ASSERT_EQ(wgs84["features"].size(), roads["features"].size());
  EXPECT_NEAR(wgs84["features"][0]["geometry"]["coordinates"][0][1].get<double>(), 48.98, 0.02);

  v1::PlanRouteRequest request;
  request.set_map_id("karlsruhe");
  request.set_mode(v1::TRAVEL_MODE_VEHICLE);
  const auto set_ends = [&](const std::array<double, 2>& from, const std::array<double, 2>& to) {
    request.mutable_start()->mutable_position_map_m()->set_x(from[0]);
    request.mutable_start()->mutable_position_map_m()->set_y(from[1]);
    request.mutable_goal()->mutable_position_map_m()->set_x(to[0]);
    request.mutable_goal()->mutable_position_map_m()->set_y(to[1]);
  };
  // The first pair of candidates at least 300 m apart that a car can drive between (some way
  // ends lie on pieces the extract cut off, or behind oneways: NOT_FOUND naming why).
  std::array<double, 2> a{}, b{};
  v1::PlanRouteResponse response;
  int tried = 0, routed = 0;
  for (size_t i = 0; i < candidates.size() && routed == 0; ++i) {
    for (size_t j = 0; j < candidates.size() && routed == 0; ++j) {
      if (std::hypot(candidates[i][0] - candidates[j][0], candidates[i][1] - candidates[j][1]) < 300) continue;
      set_ends(candidates[i], candidates[j]);
      response.Clear();
      const grpc::Status status = PlanRoute(request, &response);
      ++tried;
      if (status.ok()) {
        ++routed;
        a = candidates[i];
        b = candidates[j];
      } else {
        EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND) << status.error_message();
      }
    }
  }
  std::printf("vehicle route found after %d tries\n", tried);
  ASSERT_EQ(routed, 1);
  const double straight_m = std::hypot(b[0] - a[0], b[1] - a[1]);
  ASSERT_GE(response.polyline_map_m_size(), 2);
  EXPECT_EQ(response.polyline_geodetic_size(), response.polyline_map_m_size());
  EXPECT_GE(response.length_m(), straight_m - 1e-6);
  EXPECT_LT(response.length_m(), 4.0 * straight_m);
  EXPECT_NEAR(response.polyline_map_m(0).x(), a[0], 1e-6);
  EXPECT_NEAR(response.polyline_map_m(response.polyline_map_m_size() - 1).y(), b[1], 1e-6);
  EXPECT_NEAR(response.polyline_geodetic(0).lat_deg(), 48.98, 0.02);

  char query[256];
  std::snprintf(query, sizeof(query), "/api/v1/maps/karlsruhe/route?start=%.6f,%.6f&goal=%.6f,%.6f&mode=vehicle",
                a[0], a[1], b[0], b[1]);
  const json http_route = GetJson(query);
  EXPECT_NEAR(http_route["length_m"].get<double>(), response.length_m(), 1e-3);
  EXPECT_EQ(http_route["polyline_map"].size(), static_cast<size_t>(response.polyline_map_m_size()));
  EXPECT_EQ(http_route["polyline_latlon"].size(), static_cast<size_t>(response.polyline_map_m_size()));

  // On foot the network is denser (footways, no oneway): never longer than by car.
  request.set_mode(v1::TRAVEL_MODE_PEDESTRIAN);
  v1::PlanRouteResponse on_foot;
  ASSERT_TRUE(PlanRoute(request, &on_foot).ok());
  EXPECT_LE(on_foot.length_m(), response.length_m() + 1e-6);

  // A goal far off the network is refused (routes.max_snap_distance_m, default 200 m), not
  // joined to the nearest way by a straight line thousands of kilometres long.
  {
    v1::PlanRouteRequest far = request;
    far.mutable_goal()->mutable_position_map_m()->set_x(1e7);
    v1::PlanRouteResponse refused;
    const grpc::Status status = PlanRoute(far, &refused);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::OUT_OF_RANGE) << status.error_message();
    EXPECT_EQ(status.error_message().rfind("goal", 0), 0u) << status.error_message();
    EXPECT_NE(status.error_message().find("max_snap_distance_m"), std::string::npos) << status.error_message();
    // A request may ask for less than the server's limit, not more.
    v1::PlanRouteRequest tight = request;
    tight.mutable_start()->mutable_position_map_m()->set_x(a[0] + 0.0);
    tight.set_max_snap_distance_m(1e9);
    EXPECT_TRUE(PlanRoute(tight, &refused).ok());
    char far_query[256];
    std::snprintf(far_query, sizeof(far_query), "/api/v1/maps/karlsruhe/route?start=%.6f,%.6f&goal=1e7,0", a[0], a[1]);
    const json far_http = GetJson(far_query, 416);
    EXPECT_EQ(far_http["error"]["code"], "OUT_OF_RANGE");
  }

  // Bad requests name the field; a map without OSM says so.
  request.set_mode(v1::TRAVEL_MODE_UNSPECIFIED);
  grpc::Status bad = PlanRoute(request, &response);
  EXPECT_EQ(bad.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(bad.error_message().find("mode"), std::string::npos) << bad.error_message();
  request.set_mode(v1::TRAVEL_MODE_VEHICLE);
  request.clear_goal();
  bad = PlanRoute(request, &response);
  EXPECT_NE(bad.error_message().find("goal"), std::string::npos) << bad.error_message();
  request.set_map_id("no-roads");
  request.mutable_goal()->mutable_geodetic()->set_lat_deg(48.98);
  request.mutable_goal()->mutable_geodetic()->set_lon_deg(8.39);
  bad = PlanRoute(request, &response);
  EXPECT_EQ(bad.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(bad.error_message().find("no road network"), std::string::npos) << bad.error_message();
  GetJson("/api/v1/maps/no-roads/roads.geojson", 404);
  GetJson("/api/v1/maps/karlsruhe/route?start=1,2&goal=3", 400);
}

// road_layer over both transports: a sidewalk robot's map on the same extract (gRPC), one on
// both layers (HTTP), each listed with its layer; a bad layer is a 400 naming road_layer.
TEST_F(OsmServerTest, AMapForSidewalkRobotsWeighsScansAgainstFootways) {
  MapSpec foot;
  foot.map_id = "sidewalks";
  foot.origin = Geodetic{oxts_[0].lat_deg, oxts_[0].lon_deg, oxts_[0].alt_m};
  foot.osm_path = OsmPath();
  foot.road_layer = "foot";
  auto created = admin_->CreateMap(foot);
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  EXPECT_EQ(created->road_layer, "foot");
  httplib::Client http("127.0.0.1", server_->http_port());
  http.set_read_timeout(60, 0);
  const httplib::Headers admin = {{"Authorization", std::string("Bearer ") + kTestAdminToken}};
  const nlohmann::json body = {{"map_id", "both-layers"},
                               {"origin", {{"lat_deg", foot.origin->lat_deg}, {"lon_deg", foot.origin->lon_deg},
                                           {"alt_m", foot.origin->alt_m}}},
                               {"osm_path", OsmPath()},
                               {"road_layer", "both"}};
  auto made = http.Post("/api/v1/maps", admin, body.dump(), "application/json");
  ASSERT_TRUE(made);
  EXPECT_EQ(made->status, 201) << made->body;
  EXPECT_EQ(nlohmann::json::parse(made->body)["road_layer"], "both") << made->body;
  nlohmann::json bad = body;
  bad["map_id"] = "bad-layer";
  bad["road_layer"] = "sidewalk";
  auto refused = http.Post("/api/v1/maps", admin, bad.dump(), "application/json");
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->status, 400);
  EXPECT_NE(refused->body.find("road_layer: expected vehicle, foot or both"), std::string::npos) << refused->body;
  auto maps = admin_->ListMaps();
  ASSERT_TRUE(maps.ok());
  std::map<std::string, std::string> layers;
  for (const auto& m : *maps) layers[m.map_id] = m.road_layer;
  EXPECT_EQ(layers["karlsruhe"], "vehicle");
  EXPECT_EQ(layers["sidewalks"], "foot");
  EXPECT_EQ(layers["both-layers"], "both");
}

TEST_F(OsmServerTest, FramesWithoutAPoseAreLocalizedOnTheRoadNetwork) {
  auto token = admin_->RegisterRobot("car", "karlsruhe", RobotRole::kMapper);
  ASSERT_TRUE(token.ok());
  auto source = OpenReplaySource(testdata::DataPath("kitti00-semantic-mini"), ReplayPoses::kOdometry);
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  auto client = MapClient::Connect(server_->grpc_target(), WithToken(*token));
  ASSERT_TRUE(client.ok());
  std::vector<Pose> poses;
  std::mutex mutex;
  IngestOptions options;
  options.robot_id = "car";
  options.map_id = "karlsruhe";
  options.on_pose = [&](const Pose& p) {
    std::lock_guard lock(mutex);
    poses.push_back(p);
  };
  auto session = IngestSession::Open(*client, options);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  const size_t frames = (*source)->size();
  ASSERT_EQ(frames, 6u);
  for (size_t i = 0; i < frames; ++i) {
    auto f = (*source)->Read(i);
    ASSERT_TRUE(f.ok());
    ASSERT_FALSE(f->T_map_sensor.has_value());
    IngestFrame frame;
    frame.seq = i + 1;
    frame.scan = f->scan;
    frame.T_odom_base = f->T_odom_base;
    frame.T_base_sensor = f->T_base_sensor;
    // The real GNSS fix of the frame (OXTS record i of the same drive).
    frame.gnss = GnssFix{{oxts_[i].lat_deg, oxts_[i].lon_deg, oxts_[i].alt_m}, 2.0};
    ASSERT_TRUE((*session)->Send(std::move(frame)).ok());
  }
  ASSERT_TRUE((*session)->Finish(120.0).ok());
  // The session may end before the last poses come back on it; GetPose has them all.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  auto last = admin_->GetPose("car");
  while ((!last.ok() || last->seq < frames) && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    last = admin_->GetPose("car");
  }
  ASSERT_TRUE(last.ok()) << last.status().ToString();
  EXPECT_EQ(last->seq, frames);
  EXPECT_EQ(last->source, PoseSource::kLocalized);
  ASSERT_EQ(last->covariance_x_y_yaw.size(), 9u);
  EXPECT_GT(last->covariance_x_y_yaw[0], 0.0);
  // The filter started in a 20 m circle around the first fix; after six real scans its estimate
  // lies on the road near the car (GPS about 1 m from it).
  const double error_m = GroundDistanceM(last->base_geodetic.lat_deg, last->base_geodetic.lon_deg,
                                         oxts_[frames - 1].lat_deg, oxts_[frames - 1].lon_deg);
  std::printf("localized pose after %zu real scans: %.2f m from the OXTS fix, converged %d, sd x %.2f m\n", frames,
              error_m, last->converged ? 1 : 0, std::sqrt(last->covariance_x_y_yaw[0]));
  EXPECT_LT(error_m, 15.0);
  // Only converged frames enter the map.
  RegionQuery probe;
  probe.map_id = "karlsruhe";
  probe.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  auto region = admin_->GetRegion(probe);
  ASSERT_TRUE(region.ok());
  size_t converged = 0;
  {
    std::lock_guard lock(mutex);
    for (const Pose& p : poses) converged += p.converged;
  }
  if (last->converged) {
    EXPECT_GT(region->map_version, 0u);
  }
  EXPECT_LE(region->map_version, frames);
  if (poses.size() == frames) {
    EXPECT_EQ(region->map_version, converged);
  }
  auto trajectory = GetJson("/api/v1/robots/car/trajectory");
  ASSERT_EQ(trajectory["poses"].size(), frames);
  EXPECT_EQ(trajectory["poses"][0]["source"], "POSE_SOURCE_LOCALIZED");
}

}  // namespace
}  // namespace mapserver::integration

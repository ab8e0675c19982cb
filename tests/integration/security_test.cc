// Tokens, limits, TLS and bad input against the real `mapserver` binary over loopback gRPC and
// HTTP: every refusal carries the right status naming the field, and the server keeps serving and
// keeps every frame it acknowledged. Frames here are small synthetic walls (labelled synthetic):
// what matters is the transport, not the scene.
#include <arpa/inet.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/map_client.h"
#include "mapserver/v1/admin.grpc.pb.h"
#include "mapserver/v1/ingest.grpc.pb.h"
#include "mapserver/v1/map.grpc.pb.h"
#include "common/scan.h"
#include "tests/integration/expect_serving.h"
#include "tests/integration/raw_grpc.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

// After the Eigen-using headers (resolv.h's `_res` macro).
#include <httplib.h>

namespace mapserver::integration {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

namespace v1 = ::mapserver::v1;
constexpr auto kCallTimeout = std::chrono::seconds(20);

void Prepare(grpc::ClientContext* context, const std::string& token) { PrepareContext(context, token, kCallTimeout); }

void SetIdentity(v1::Transform* t) {
  t->mutable_translation_m();
  t->mutable_rotation()->set_w(1.0);
}

// A synthetic frame: a 2 m x 2 m wall 5 m ahead, `n` points (or the given raw points).
v1::ScanFrame SyntheticFrame(uint64_t seq, size_t n = 400) {
  std::vector<PointXYZI> points;
  const auto side = static_cast<size_t>(std::ceil(std::sqrt(static_cast<double>(n))));
  for (size_t i = 0; i < n; ++i) {
    points.push_back({5.0f, static_cast<float>(i % side) * 0.1f - 1.0f, static_cast<float>(i / side) * 0.1f - 1.0f, 0.5f});
  }
  v1::ScanFrame frame;
  frame.set_seq(seq);
  frame.set_timestamp_s(0.1 * static_cast<double>(seq));
  frame.set_point_count(static_cast<uint32_t>(points.size()));
  frame.set_points(std::string(reinterpret_cast<const char*>(points.data()), points.size() * sizeof(PointXYZI)));
  SetIdentity(frame.mutable_t_odom_base());
  SetIdentity(frame.mutable_t_base_sensor());
  SetIdentity(frame.mutable_t_map_sensor());
  return frame;
}

struct IngestOutcome {
  grpc::Status status;              // of the stream
  std::vector<v1::Ack> acks;        // in arrival order
  bool accepted = false;            // got SessionAccepted
};

// One ingest stream as (map, robot) with `token`: SessionStart, the frames, WritesDone, then every
// response until the server ends the stream.
IngestOutcome RunIngest(const std::shared_ptr<grpc::Channel>& channel, const std::string& token,
                        const std::string& map_id, const std::string& robot_id,
                        const std::vector<v1::ScanFrame>& frames) {
  auto stub = v1::IngestService::NewStub(channel);
  grpc::ClientContext context;
  Prepare(&context, token);
  auto stream = stub->Ingest(&context);
  IngestOutcome out;
  v1::IngestRequest start;
  start.mutable_session_start()->set_robot_id(robot_id);
  start.mutable_session_start()->set_map_id(map_id);
  if (stream->Write(start)) {
    for (const v1::ScanFrame& frame : frames) {
      v1::IngestRequest request;
      *request.mutable_frame() = frame;
      if (!stream->Write(request)) break;
    }
  }
  // Half-close only once every frame is answered: the server ends the session at WritesDone.
  v1::IngestResponse response;
  size_t answered = 0;
  while (answered < frames.size() && stream->Read(&response)) {
    if (response.has_session_accepted()) out.accepted = true;
    if (response.has_ack()) {
      out.acks.push_back(response.ack());
      ++answered;
    }
  }
  stream->WritesDone();
  while (stream->Read(&response)) {
    if (response.has_ack()) out.acks.push_back(response.ack());
  }
  out.status = stream->Finish();
  return out;
}

std::string Trimmed(std::string text) {
  while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back()))) text.pop_back();
  return text;
}

class SecurityTest : public ::testing::Test {
 protected:
  void SetUp() override { StartServer(R"("limits": {"max_points_per_frame": 5000})"); }
  void TearDown() override {
    if (server_ != nullptr) server_->process().Kill();
  }

  void StartServer(const std::string& extra, const std::string& data_dir = "data") {
    auto server = ServerProcess::Start(temp_.path(), TestServerConfig(temp_.File(data_dir), extra));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    channel_ = grpc::CreateChannel(server_->grpc_target(), grpc::InsecureChannelCredentials());
    auto admin = MapClient::Connect(server_->grpc_target(), WithToken(kTestAdminToken));
    ASSERT_TRUE(admin.ok());
    MapSpec spec;
    spec.map_id = "street";
    spec.origin = Geodetic{49.0, 8.4, 110.0};
    ASSERT_TRUE(admin->CreateMap(spec).ok());
    auto token = admin->RegisterRobot("car1", "street", RobotRole::kMapper);
    ASSERT_TRUE(token.ok()) << token.status().ToString();
    robot_token_ = *token;
    auto other = admin->RegisterRobot("car2", "street", RobotRole::kMapper);
    ASSERT_TRUE(other.ok());
    auto viewer_robot = admin->RegisterRobot("display1", "street", RobotRole::kViewer);
    ASSERT_TRUE(viewer_robot.ok());
    viewer_robot_token_ = *viewer_robot;
  }

  // The server still answers health checks and an authorised query.
  void ExpectStillServing() { ExpectServing(server_->grpc_target(), kTestViewerToken, "street"); }

  uint64_t MapVersion() {
    auto client = MapClient::Connect(server_->grpc_target(), WithToken(kTestViewerToken));
    RegionQuery q;
    q.map_id = "street";
    q.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
    auto r = client->GetRegion(q);
    return r.ok() ? r->map_version : 0;
  }

  httplib::Client Http() {
    httplib::Client http("127.0.0.1", server_->http_port());
    http.set_read_timeout(20, 0);
    return http;
  }

  testdata::TempDir temp_;
  std::unique_ptr<ServerProcess> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::string robot_token_;
  std::string viewer_robot_token_;
};

void ExpectStatus(const grpc::Status& status, grpc::StatusCode code, const std::string& text) {
  EXPECT_EQ(status.error_code(), code) << status.error_message();
  EXPECT_NE(status.error_message().find(text), std::string::npos) << status.error_message();
}

TEST_F(SecurityTest, GrpcCallsNeedAValidTokenWithTheRightRole) {
  auto map_stub = v1::MapService::NewStub(channel_);
  auto admin_stub = v1::AdminService::NewStub(channel_);
  v1::GetRegionRequest region;
  region.set_map_id("street");
  region.mutable_box_map()->mutable_max_m()->set_x(1);
  region.mutable_box_map()->mutable_max_m()->set_y(1);
  region.mutable_box_map()->mutable_max_m()->set_z(1);
  const auto get_region = [&](const std::string& token) {
    grpc::ClientContext context;
    Prepare(&context, token);
    v1::GetRegionResponse response;
    return map_stub->GetRegion(&context, region, &response);
  };
  ExpectStatus(get_region(""), grpc::StatusCode::UNAUTHENTICATED, "authorization: missing bearer token");
  ExpectStatus(get_region("not-a-token-of-this-server"), grpc::StatusCode::UNAUTHENTICATED,
               "authorization: unknown");
  EXPECT_TRUE(get_region(kTestViewerToken).ok());
  EXPECT_TRUE(get_region(robot_token_).ok());
  EXPECT_TRUE(get_region(kTestAdminToken).ok());
  {
    grpc::ClientContext context;
    Prepare(&context, "");
    context.AddMetadata("authorization", "Basic dXNlcjpwYXNz");  // not a bearer token
    v1::GetRegionResponse response;
    ExpectStatus(map_stub->GetRegion(&context, region, &response), grpc::StatusCode::UNAUTHENTICATED,
                 "authorization");
  }

  const auto create_map = [&](const std::string& token, const std::string& id) {
    grpc::ClientContext context;
    Prepare(&context, token);
    v1::CreateMapRequest request;
    request.set_map_id(id);
    request.mutable_origin()->set_lat_deg(49.0);
    request.mutable_origin()->set_lon_deg(8.4);
    v1::MapInfo response;
    return admin_stub->CreateMap(&context, request, &response);
  };
  ExpectStatus(create_map(kTestViewerToken, "v"), grpc::StatusCode::PERMISSION_DENIED, "read-only");
  ExpectStatus(create_map(robot_token_, "r"), grpc::StatusCode::PERMISSION_DENIED, "robot \"car1\"");
  ExpectStatus(create_map("", "n"), grpc::StatusCode::UNAUTHENTICATED, "authorization");
  EXPECT_TRUE(create_map(kTestAdminToken, "second").ok());
  ExpectStillServing();
}

TEST_F(SecurityTest, OnlyTheRobotItselfOrTheAdminMayIngestAsIt) {
  const std::vector<v1::ScanFrame> one = {SyntheticFrame(1)};
  IngestOutcome viewer = RunIngest(channel_, kTestViewerToken, "street", "car1", one);
  ExpectStatus(viewer.status, grpc::StatusCode::PERMISSION_DENIED, "may not ingest");
  EXPECT_TRUE(viewer.acks.empty());
  IngestOutcome viewer_robot = RunIngest(channel_, viewer_robot_token_, "street", "display1", one);
  ExpectStatus(viewer_robot.status, grpc::StatusCode::PERMISSION_DENIED, "authorization");
  IngestOutcome missing = RunIngest(channel_, "", "street", "car1", one);
  ExpectStatus(missing.status, grpc::StatusCode::UNAUTHENTICATED, "authorization");
  IngestOutcome wrong = RunIngest(channel_, "0123456789abcdef0123456789abcdef", "street", "car1", one);
  ExpectStatus(wrong.status, grpc::StatusCode::UNAUTHENTICATED, "authorization");
  IngestOutcome impostor = RunIngest(channel_, robot_token_, "street", "car2", one);
  ExpectStatus(impostor.status, grpc::StatusCode::PERMISSION_DENIED, "may not ingest as robot \"car2\"");
  EXPECT_EQ(MapVersion(), 0u);  // nothing got in

  IngestOutcome own = RunIngest(channel_, robot_token_, "street", "car1", one);
  EXPECT_TRUE(own.status.ok()) << own.status.error_message();
  ASSERT_EQ(own.acks.size(), 1u);
  EXPECT_TRUE(own.acks[0].durable());
  IngestOutcome admin = RunIngest(channel_, kTestAdminToken, "street", "car2", {SyntheticFrame(1)});
  EXPECT_TRUE(admin.status.ok()) << admin.status.error_message();
  ASSERT_EQ(admin.acks.size(), 1u);
  EXPECT_TRUE(admin.acks[0].durable());
  ExpectStillServing();
}

TEST_F(SecurityTest, RobotTokensReadOnlyTheirMapAndAreStoredAsSaltedHashes) {
  auto admin = MapClient::Connect(server_->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(admin.ok());
  MapSpec other;
  other.map_id = "yard";
  other.origin = Geodetic{49.1, 8.5, 110.0};
  ASSERT_TRUE(admin->CreateMap(other).ok());
  auto robot = MapClient::Connect(server_->grpc_target(), WithToken(robot_token_));
  ASSERT_TRUE(robot.ok());
  RegionQuery own;
  own.map_id = "street";
  own.box_map = {-1, -1, -1, 1, 1, 1};
  EXPECT_TRUE(robot->GetRegion(own).ok());
  RegionQuery foreign = own;
  foreign.map_id = "yard";
  const auto denied = robot->GetRegion(foreign);
  ASSERT_FALSE(denied.ok());
  EXPECT_EQ(denied.status().code(), StatusCode::kPermissionDenied) << denied.status().ToString();
  EXPECT_NE(denied.status().message().find("yard"), std::string::npos) << denied.status().ToString();
  // ListMaps shows a robot its own map only; viewers see every map.
  auto robot_maps = robot->ListMaps();
  ASSERT_TRUE(robot_maps.ok());
  ASSERT_EQ(robot_maps->size(), 1u);
  EXPECT_EQ((*robot_maps)[0].map_id, "street");
  auto viewer = MapClient::Connect(server_->grpc_target(), WithToken(kTestViewerToken));
  ASSERT_TRUE(viewer.ok());
  EXPECT_TRUE(viewer->GetRegion(foreign).ok());
  EXPECT_EQ(viewer->ListMaps()->size(), 2u);
  // The same over HTTP: 403 naming the map.
  httplib::Client http = Http();
  const httplib::Headers robot_auth = {{"Authorization", "Bearer " + robot_token_}};
  auto forbidden = http.Get("/api/v1/maps/yard/region?box=-1,-1,-1,1,1,1", robot_auth);
  ASSERT_TRUE(forbidden);
  EXPECT_EQ(forbidden->status, 403) << forbidden->body;
  EXPECT_NE(forbidden->body.find("yard"), std::string::npos) << forbidden->body;
  auto allowed = http.Get("/api/v1/maps/street/region?box=-1,-1,-1,1,1,1", robot_auth);
  ASSERT_TRUE(allowed);
  EXPECT_EQ(allowed->status, 200) << allowed->body;
  // The registry on disk (the database's files: its write-ahead log holds the robot records)
  // holds no token, only salted hashes.
  std::string registry;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(temp_.File("data") + "/db")) {
    if (!entry.is_regular_file()) continue;
    auto bytes = testdata::ReadFile(entry.path().string());
    if (bytes.ok()) registry += *bytes;
  }
  EXPECT_NE(registry.find("token_sha256"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(temp_.File("data") + "/robots.json"));
  for (const std::string& token : {robot_token_, viewer_robot_token_}) {
    EXPECT_EQ(registry.find(token), std::string::npos);
    EXPECT_EQ(registry.find(token.substr(4, 16)), std::string::npos);  // not even a part of it
  }
  ExpectStillServing();
}

TEST_F(SecurityTest, RotatingATokenEndsTheOpenSessionAndRevokingEndsTheRobot) {
  auto stub = v1::IngestService::NewStub(channel_);
  grpc::ClientContext context;
  Prepare(&context, robot_token_);
  auto stream = stub->Ingest(&context);
  v1::IngestRequest start;
  start.mutable_session_start()->set_robot_id("car1");
  start.mutable_session_start()->set_map_id("street");
  ASSERT_TRUE(stream->Write(start));
  v1::IngestRequest frame;
  *frame.mutable_frame() = SyntheticFrame(1);
  ASSERT_TRUE(stream->Write(frame));
  v1::IngestResponse response;
  bool acked = false;
  while (!acked && stream->Read(&response)) acked = response.has_ack() && response.ack().durable();
  ASSERT_TRUE(acked);

  auto admin = MapClient::Connect(server_->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(admin.ok());
  auto rotated = admin->RotateRobotToken("car1", "street");
  ASSERT_TRUE(rotated.ok()) << rotated.status().ToString();
  EXPECT_NE(*rotated, robot_token_);
  // The open session ends: its next frame is not taken and the stream ends UNAUTHENTICATED.
  *frame.mutable_frame() = SyntheticFrame(2);
  stream->Write(frame);
  while (stream->Read(&response)) EXPECT_FALSE(response.has_ack() && response.ack().seq() == 2);
  ExpectStatus(stream->Finish(), grpc::StatusCode::UNAUTHENTICATED, "robot \"car1\" was rotated or revoked");
  // The old token is unknown now; the new one ingests and reads.
  IngestOutcome old_token = RunIngest(channel_, robot_token_, "street", "car1", {SyntheticFrame(2)});
  ExpectStatus(old_token.status, grpc::StatusCode::UNAUTHENTICATED, "authorization: unknown");
  IngestOutcome new_token = RunIngest(channel_, *rotated, "street", "car1", {SyntheticFrame(2)});
  EXPECT_TRUE(new_token.status.ok()) << new_token.status.error_message();
  ASSERT_EQ(new_token.acks.size(), 1u);
  EXPECT_TRUE(new_token.acks[0].durable());

  // Only the admin rotates or revokes; over HTTP too.
  httplib::Client http = Http();
  const httplib::Headers viewer_auth = {{"Authorization", std::string("Bearer ") + kTestViewerToken}};
  const httplib::Headers admin_auth = {{"Authorization", std::string("Bearer ") + kTestAdminToken}};
  auto refused = http.Delete("/api/v1/maps/street/robots/car2", viewer_auth);
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->status, 403) << refused->body;
  auto by_robot = admin->RevokeRobot("car2", "street");
  ASSERT_TRUE(by_robot.ok()) << by_robot.ToString();
  auto again = http.Delete("/api/v1/maps/street/robots/car2", admin_auth);
  ASSERT_TRUE(again);
  EXPECT_EQ(again->status, 404) << again->body;
  EXPECT_NE(again->body.find("car2"), std::string::npos) << again->body;
  auto http_rotate = http.Post("/api/v1/maps/street/robots/car1/token", admin_auth, "", "application/json");
  ASSERT_TRUE(http_rotate);
  ASSERT_EQ(http_rotate->status, 200) << http_rotate->body;
  const auto body = nlohmann::json::parse(http_rotate->body);
  const std::string third = body.at("token").get<std::string>();
  EXPECT_EQ(third.rfind("ms1_", 0), 0u) << third;
  EXPECT_EQ(third.size(), 4u + 64u);
  // car1's second token is dead, the third works; car2 is gone from the list.
  auto with_second = http.Get("/api/v1/maps/street", {{"Authorization", "Bearer " + *rotated}});
  ASSERT_TRUE(with_second);
  EXPECT_EQ(with_second->status, 401);
  auto with_third = http.Get("/api/v1/maps/street", {{"Authorization", "Bearer " + third}});
  ASSERT_TRUE(with_third);
  EXPECT_EQ(with_third->status, 200) << with_third->body;
  auto robots = admin->ListRobots("street");
  ASSERT_TRUE(robots.ok());
  bool car1_listed = false;
  for (const RobotInfo& info : *robots) {
    EXPECT_NE(info.robot_id, "car2");
    if (info.robot_id != "car1") continue;
    car1_listed = true;
    EXPECT_EQ(info.last_durable_seq, 2u);  // what it sent stays: frame 1, and frame 2 with its new token
  }
  EXPECT_TRUE(car1_listed);
  ExpectStillServing();
}

TEST_F(SecurityTest, BadFramesAreRejectedNamingTheFieldAndGoodOnesStillLand) {
  std::vector<v1::ScanFrame> frames;
  v1::ScanFrame nan_point = SyntheticFrame(1, 100);
  {
    std::string bytes = nan_point.points();
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(bytes.data() + 16 * 7 + 4, &nan, sizeof(nan));  // point 7, y
    nan_point.set_points(bytes);
  }
  frames.push_back(nan_point);
  v1::ScanFrame inf_point = SyntheticFrame(2, 100);
  {
    std::string bytes = inf_point.points();
    const float inf = std::numeric_limits<float>::infinity();
    std::memcpy(bytes.data() + 16 * 3, &inf, sizeof(inf));  // point 3, x
    inf_point.set_points(bytes);
  }
  frames.push_back(inf_point);
  v1::ScanFrame empty = SyntheticFrame(3, 100);
  empty.set_point_count(0);
  empty.clear_points();
  frames.push_back(empty);
  frames.push_back(SyntheticFrame(4, 6000));  // above limits.max_points_per_frame = 5000
  v1::ScanFrame short_points = SyntheticFrame(5, 100);
  short_points.set_points(short_points.points().substr(0, 100));  // fewer bytes than point_count says
  frames.push_back(short_points);
  v1::ScanFrame no_odometry = SyntheticFrame(6, 100);
  no_odometry.clear_t_odom_base();
  frames.push_back(no_odometry);
  frames.push_back(SyntheticFrame(7, 400));  // a good one after all that

  IngestOutcome out = RunIngest(channel_, robot_token_, "street", "car1", frames);
  EXPECT_TRUE(out.status.ok()) << out.status.error_message();
  ASSERT_EQ(out.acks.size(), frames.size());
  const std::vector<std::pair<uint64_t, std::string>> expected = {
      {1, "frame.points[7]"}, {2, "frame.points[3]"}, {3, "frame.point_count"},
      {4, "frame.point_count"}, {5, "frame.points"}, {6, "frame.t_odom_base"}};
  for (const auto& [seq, field] : expected) {
    const v1::Ack& ack = out.acks[seq - 1];
    EXPECT_EQ(ack.seq(), seq);
    EXPECT_FALSE(ack.durable()) << seq;
    EXPECT_NE(ack.rejection().find(field), std::string::npos) << seq << ": " << ack.rejection();
  }
  EXPECT_NE(out.acks[3].rejection().find("5000"), std::string::npos) << out.acks[3].rejection();
  EXPECT_TRUE(out.acks[6].durable()) << out.acks[6].rejection();
  EXPECT_TRUE(out.acks[6].rejection().empty());

  // Unknown map and unknown robot end the stream with NOT_FOUND naming them.
  ExpectStatus(RunIngest(channel_, kTestAdminToken, "nosuchmap", "car1", {SyntheticFrame(8)}).status,
               grpc::StatusCode::NOT_FOUND, "nosuchmap");
  ExpectStatus(RunIngest(channel_, kTestAdminToken, "street", "ghost", {SyntheticFrame(8)}).status,
               grpc::StatusCode::NOT_FOUND, "session_start.robot_id");

  // Exactly the good frame is in the map, and the server goes on.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (MapVersion() < 1 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(MapVersion(), 1u);
  ExpectStillServing();
}

TEST_F(SecurityTest, MalformedProtobufBytesAreRefusedAndTheServerGoesOn) {
  // A length-delimited field whose length runs past the end of the message.
  const std::string garbage = "\x0a\xff\xff\xff\x0f" "abc";
  for (const char* method : {"/mapserver.v1.MapService/GetRegion", "/mapserver.v1.AdminService/CreateMap"}) {
    grpc::ClientContext context;
    Prepare(&context, kTestAdminToken);
    ExpectStatus(RawUnaryCall(channel_, method, garbage, &context).status, grpc::StatusCode::INVALID_ARGUMENT,
                 "request: the bytes are not a mapserver.v1.");
  }
  ExpectStillServing();
}

// A generic call of `method` sending `messages` as raw bytes: the status it ends with.
grpc::Status RawStreamCall(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                           const std::vector<std::string>& messages, const std::string& token) {
  grpc::ClientContext context;
  Prepare(&context, token);
  return integration::RawStreamCall(channel, method, messages, &context);
}

TEST_F(SecurityTest, MalformedBytesOnStreamsEndThemWithInvalidArgument) {
  const std::string garbage = "\x0a\xff\xff\xff\x0f" "abc";
  for (const char* method : {"/mapserver.v1.MapService/StreamChanges", "/mapserver.v1.MapService/ExportMap",
                             "/mapserver.v1.LocalizationService/StreamPoses"}) {
    ExpectStatus(RawStreamCall(channel_, method, {garbage}, kTestAdminToken), grpc::StatusCode::INVALID_ARGUMENT,
                 "request: the bytes are not a mapserver.v1.");
  }
  // Ingest: garbage as the first message, and after a good SessionStart.
  ExpectStatus(RawStreamCall(channel_, "/mapserver.v1.IngestService/Ingest", {garbage}, robot_token_),
               grpc::StatusCode::INVALID_ARGUMENT, "the bytes are not a mapserver.v1.IngestRequest");
  v1::IngestRequest start;
  start.mutable_session_start()->set_robot_id("car1");
  start.mutable_session_start()->set_map_id("street");
  v1::IngestRequest frame;
  *frame.mutable_frame() = SyntheticFrame(1);
  ExpectStatus(RawStreamCall(channel_, "/mapserver.v1.IngestService/Ingest",
                             {start.SerializeAsString(), frame.SerializeAsString(), garbage}, robot_token_),
               grpc::StatusCode::INVALID_ARGUMENT, "the bytes are not a mapserver.v1.IngestRequest");
  // The frame before the garbage was stored.
  auto admin = MapClient::Connect(server_->grpc_target(), WithToken(kTestAdminToken));
  auto robots = admin->ListRobots("street");
  ASSERT_TRUE(robots.ok());
  for (const RobotInfo& info : *robots) {
    if (info.robot_id == "car1") {
      EXPECT_EQ(info.last_durable_seq, 1u);
    }
  }
  ExpectStillServing();
}

TEST_F(SecurityTest, IngestProtocolErrorsEndTheStreamAsTheProtoSays) {
  v1::IngestRequest start;
  start.mutable_session_start()->set_robot_id("car1");
  start.mutable_session_start()->set_map_id("street");
  v1::IngestRequest frame;
  *frame.mutable_frame() = SyntheticFrame(1);
  const std::string method = "/mapserver.v1.IngestService/Ingest";
  ExpectStatus(RawStreamCall(channel_, method, {frame.SerializeAsString()}, robot_token_),
               grpc::StatusCode::FAILED_PRECONDITION, "session_start: the first message");
  ExpectStatus(RawStreamCall(channel_, method, {start.SerializeAsString(), start.SerializeAsString()}, robot_token_),
               grpc::StatusCode::FAILED_PRECONDITION, "session_start: a stream has one SessionStart");
  v1::IngestRequest empty;  // neither a frame nor a SessionStart
  ExpectStatus(RawStreamCall(channel_, method, {start.SerializeAsString(), empty.SerializeAsString()}, robot_token_),
               grpc::StatusCode::FAILED_PRECONDITION, "frame: expected a ScanFrame");

  // Skipped seqs: up to 3, then 13, then 8 (never stored, below the last durable one): refused,
  // naming seq, and never acked durable.
  std::vector<v1::ScanFrame> frames = {SyntheticFrame(1), SyntheticFrame(2), SyntheticFrame(3), SyntheticFrame(13),
                                       SyntheticFrame(8), SyntheticFrame(3)};
  IngestOutcome out = RunIngest(channel_, robot_token_, "street", "car1", frames);
  EXPECT_TRUE(out.status.ok()) << out.status.error_message();
  ASSERT_EQ(out.acks.size(), frames.size());
  for (size_t i = 0; i < 4; ++i) EXPECT_TRUE(out.acks[i].durable()) << i;
  EXPECT_EQ(out.acks[4].seq(), 8u);
  EXPECT_FALSE(out.acks[4].durable());
  EXPECT_FALSE(out.acks[4].duplicate());
  EXPECT_EQ(out.acks[4].rejection().rfind("seq:", 0), 0u) << out.acks[4].rejection();
  EXPECT_TRUE(out.acks[5].durable());  // 3 was stored: a true duplicate
  EXPECT_TRUE(out.acks[5].duplicate());
  ExpectStillServing();
}

TEST_F(SecurityTest, OutOfRangeBoxesGetStatusesNamingTheField) {
  auto client = MapClient::Connect(server_->grpc_target(), WithToken(kTestViewerToken));
  ASSERT_TRUE(client.ok());
  RegionQuery inverted;
  inverted.map_id = "street";
  inverted.box_map = {5, 0, 0, -5, 1, 1};  // min.x > max.x
  auto r = client->GetRegion(inverted);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("box_map"), std::string::npos) << r.status().message();
  RegionQuery nan_box = inverted;
  nan_box.box_map = {0, 0, 0, std::nan(""), 1, 1};
  r = client->GetRegion(nan_box);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("box_map"), std::string::npos) << r.status().message();

  auto http = Http();
  const httplib::Headers auth = {{"Authorization", std::string("Bearer ") + kTestViewerToken}};
  for (const char* query : {"box=5,0,0,-5,1,1", "box=0,0,0,1,1", "box=0,0,0,nan,1,1", "box=0,0,0,1e400,1,1"}) {
    auto res = http.Get((std::string("/api/v1/maps/street/region?") + query).c_str(), auth);
    ASSERT_TRUE(res) << query;
    EXPECT_EQ(res->status, 400) << query << ": " << res->body;
    EXPECT_NE(res->body.find("box"), std::string::npos) << query << ": " << res->body;
  }
  auto costmap = http.Get("/api/v1/maps/street/costmap?box=0,0,-1,1&z=0,1", auth);
  ASSERT_TRUE(costmap);
  EXPECT_EQ(costmap->status, 400) << costmap->body;
  ExpectStillServing();
}

TEST_F(SecurityTest, HttpNeedsATokenAndRefusesTruncatedOrOversizedBodies) {
  auto http = Http();
  auto missing = http.Get("/api/v1/maps");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 401);
  EXPECT_EQ(missing->get_header_value("WWW-Authenticate"), "Bearer");
  EXPECT_NE(missing->body.find("authorization"), std::string::npos) << missing->body;
  auto wrong = http.Get("/api/v1/maps", {{"Authorization", "Bearer nope-nope-nope-nope"}});
  ASSERT_TRUE(wrong);
  EXPECT_EQ(wrong->status, 401);
  const httplib::Headers viewer = {{"Authorization", std::string("Bearer ") + kTestViewerToken}};
  auto listed = http.Get("/api/v1/maps", viewer);
  ASSERT_TRUE(listed);
  EXPECT_EQ(listed->status, 200) << listed->body;
  // EventSource cannot send headers: access_token in the query does the same.
  auto by_param = http.Get((std::string("/api/v1/maps/street?access_token=") + kTestViewerToken).c_str());
  ASSERT_TRUE(by_param);
  EXPECT_EQ(by_param->status, 200) << by_param->body;
  // Health and the OpenAPI document need no token.
  EXPECT_EQ(http.Get("/healthz")->status, 200);
  EXPECT_EQ(http.Get("/api/v1/openapi.json")->status, 200);

  const std::string body = R"({"map_id": "web", "origin": {"lat_deg": 49.0, "lon_deg": 8.4}})";
  auto as_viewer = http.Post("/api/v1/maps", viewer, body, "application/json");
  ASSERT_TRUE(as_viewer);
  EXPECT_EQ(as_viewer->status, 403) << as_viewer->body;
  const httplib::Headers admin = {{"Authorization", std::string("Bearer ") + kTestAdminToken}};
  auto bad_field = http.Post("/api/v1/maps", admin, R"({"map_id": "web", "origin": {"lat_deg": "north"}})",
                             "application/json");
  ASSERT_TRUE(bad_field);
  EXPECT_EQ(bad_field->status, 400);
  EXPECT_NE(bad_field->body.find("origin.lat_deg"), std::string::npos) << bad_field->body;
  auto cut_json = http.Post("/api/v1/maps", admin, body.substr(0, body.size() / 2), "application/json");
  ASSERT_TRUE(cut_json);
  EXPECT_EQ(cut_json->status, 400);
  EXPECT_NE(cut_json->body.find("body"), std::string::npos) << cut_json->body;

  // A body shorter than its Content-Length, then the client goes away: nothing is created.
  {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    ASSERT_GE(fd, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(static_cast<uint16_t>(server_->http_port()));
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(::connect(fd, reinterpret_cast<const sockaddr*>(&address), sizeof(address)), 0);
    const std::string partial = "POST /api/v1/maps HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " +
                                std::string(kTestAdminToken) + "\r\nContent-Type: application/json\r\n" +
                                "Content-Length: " + std::to_string(body.size()) + "\r\n\r\n" +
                                body.substr(0, 20);
    ASSERT_EQ(::send(fd, partial.data(), partial.size(), 0), static_cast<ssize_t>(partial.size()));
    ::shutdown(fd, SHUT_WR);
    char buffer[512];
    while (::recv(fd, buffer, sizeof(buffer), 0) > 0) {
    }
    ::close(fd);
  }
  auto not_created = http.Get("/api/v1/maps/web", viewer);
  ASSERT_TRUE(not_created);
  EXPECT_EQ(not_created->status, 404) << not_created->body;

  // Bodies above http.max_body_bytes (1 MiB by default) get 413 before they are read.
  auto huge = http.Post("/api/v1/maps", admin, std::string(2u << 20, ' '), "application/json");
  ASSERT_TRUE(huge);
  EXPECT_EQ(huge->status, 413);

  auto bad_tracing = http.Post("/api/v1/maps", admin,
                               R"({"map_id": "web", "origin": {"lat_deg": 49.0, "lon_deg": 8.4}, "ray_tracing": "all"})",
                               "application/json");
  ASSERT_TRUE(bad_tracing);
  EXPECT_EQ(bad_tracing->status, 400);
  EXPECT_NE(bad_tracing->body.find("ray_tracing"), std::string::npos) << bad_tracing->body;

  auto created = http.Post("/api/v1/maps", admin, body, "application/json");
  ASSERT_TRUE(created);
  EXPECT_EQ(created->status, 201) << created->body;
  EXPECT_NE(created->body.find(R"("ray_tracing":"end_cell")"), std::string::npos) << created->body;
  auto exact = http.Post("/api/v1/maps", admin,
                         R"({"map_id": "web-exact", "origin": {"lat_deg": 49.0, "lon_deg": 8.4}, "ray_tracing": "every_ray"})",
                         "application/json");
  ASSERT_TRUE(exact);
  EXPECT_EQ(exact->status, 201) << exact->body;
  EXPECT_NE(exact->body.find(R"("ray_tracing":"every_ray")"), std::string::npos) << exact->body;
  ExpectStillServing();
}

TEST_F(SecurityTest, FastRobotsAreSlowedToTheFrameRateLimitWithoutLosingFrames) {
  server_->process().Kill();
  server_.reset();
  StartServer(R"("limits": {"max_frames_per_s": 5})", "data-rate-limited");
  std::vector<v1::ScanFrame> frames;
  for (uint64_t seq = 1; seq <= 15; ++seq) frames.push_back(SyntheticFrame(seq, 100));
  const auto start = std::chrono::steady_clock::now();
  IngestOutcome out = RunIngest(channel_, robot_token_, "street", "car1", frames);
  const double elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_TRUE(out.status.ok()) << out.status.error_message();
  ASSERT_EQ(out.acks.size(), frames.size());
  for (const v1::Ack& ack : out.acks) EXPECT_TRUE(ack.durable()) << ack.seq() << ": " << ack.rejection();
  // A burst of 5 (one second's worth), then 10 more at 5 per second: at least 2 s.
  EXPECT_GE(elapsed_s, 1.8);
}

TEST(SecurityTokenFilesTest, TokensAreGeneratedIntoTheDataDirWithOwnerOnlyAccess) {
  const testdata::TempDir temp;
  auto server = ServerProcess::Start(temp.path(), TestServerConfig(temp.File("data"), R"("auth": {"enabled": true})"));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  for (const char* name : {"admin.token", "viewer.token"}) {
    struct stat info {};
    ASSERT_EQ(::stat(temp.File("data/" + std::string(name)).c_str(), &info), 0) << name;
    EXPECT_EQ(info.st_mode & 0777, 0600u) << name;
  }
  std::ifstream admin_file(temp.File("data/admin.token"));
  std::stringstream admin_text;
  admin_text << admin_file.rdbuf();
  const std::string admin_token = Trimmed(admin_text.str());
  EXPECT_EQ(admin_token.size(), 32u);
  auto client = MapClient::Connect((*server)->grpc_target(), WithToken(admin_token));
  ASSERT_TRUE(client.ok());
  MapSpec spec;
  spec.map_id = "m";
  spec.origin = Geodetic{49.0, 8.4, 0.0};
  EXPECT_TRUE(client->CreateMap(spec).ok());
  // The log names the token files but never prints a token.
  (*server)->process().Kill();
  const std::string log = (*server)->process().Stderr();
  EXPECT_NE(log.find("admin.token"), std::string::npos);
  EXPECT_EQ(log.find(admin_token), std::string::npos);
}

// A self-signed certificate for 127.0.0.1 made with the openssl command line.
bool MakeSelfSignedCertificate(const testdata::TempDir& temp) {
  const std::string command = "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=localhost "
                              "-addext subjectAltName=IP:127.0.0.1,DNS:localhost -keyout " +
                              temp.File("key.pem") + " -out " + temp.File("cert.pem") + " >/dev/null 2>&1";
  return std::system(command.c_str()) == 0;
}

TEST(SecurityTlsTest, GrpcAndHttpServeOverTlsWithTheConfiguredCertificate) {
  const testdata::TempDir temp;
  ASSERT_TRUE(MakeSelfSignedCertificate(temp)) << "openssl could not make a test certificate";
  const std::string extra = R"("tls": {"cert_file": ")" + temp.File("cert.pem") + R"(", "key_file": ")" +
                            temp.File("key.pem") + R"("})";
  auto server = ServerProcess::Start(temp.path(), TestServerConfig(temp.File("data"), extra));
  ASSERT_TRUE(server.ok()) << server.status().ToString();

  std::ifstream cert_file(temp.File("cert.pem"));
  std::stringstream cert;
  cert << cert_file.rdbuf();
  ClientOptions tls = WithToken(kTestAdminToken);
  tls.tls = true;
  tls.tls_root_certs_pem = cert.str();
  auto client = MapClient::Connect((*server)->grpc_target(), tls);
  ASSERT_TRUE(client.ok());
  auto health = client->Health();
  ASSERT_TRUE(health.ok()) << health.status().ToString();
  EXPECT_EQ(*health, HealthState::kServing);
  MapSpec spec;
  spec.map_id = "secure";
  spec.origin = Geodetic{49.0, 8.4, 0.0};
  EXPECT_TRUE(client->CreateMap(spec).ok());

  ClientOptions plain = WithToken(kTestAdminToken);
  plain.timeout_s = 3.0;
  auto plaintext = MapClient::Connect((*server)->grpc_target(), plain);
  ASSERT_TRUE(plaintext.ok());
  EXPECT_FALSE(plaintext->Health().ok());

  httplib::SSLClient https("127.0.0.1", (*server)->http_port());
  https.set_ca_cert_path(temp.File("cert.pem").c_str());
  https.enable_server_certificate_verification(true);
  auto res = https.Get("/api/v1/maps/secure", {{"Authorization", std::string("Bearer ") + kTestAdminToken}});
  ASSERT_TRUE(res) << httplib::to_string(res.error());
  EXPECT_EQ(res->status, 200) << res->body;
}

}  // namespace
}  // namespace mapserver::integration

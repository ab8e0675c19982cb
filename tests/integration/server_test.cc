// End-to-end tests of the server skeleton: the real `mapserver` binary as a child process,
// talked to over real gRPC and HTTP connections on loopback.

#include <google/protobuf/descriptor.pb.h>
#include <grpcpp/client_context.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>
#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <memory>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "client/map_client.h"
// After Eigen (via map_client.h): httplib pulls in resolv.h, whose _res macro breaks Eigen.
#include <httplib.h>
#include "grpc/health/v1/health.grpc.pb.h"
#include "mapserver/v1/admin.grpc.pb.h"
#include "mapserver/v1/ingest.grpc.pb.h"
#include "mapserver/v1/localization.grpc.pb.h"
#include "mapserver/v1/map.grpc.pb.h"
#include "mapserver/v1/planning.grpc.pb.h"
#include "reflection_subset.grpc.pb.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

namespace mapserver::integration {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

namespace v1 = ::mapserver::v1;
namespace health_v1 = ::grpc::health::v1;
namespace reflection = ::grpc::reflection::v1alpha;

constexpr auto kCallTimeout = std::chrono::seconds(10);

const std::vector<std::string>& MapserverServices() {
  static const std::vector<std::string> kServices = {
      "mapserver.v1.IngestService", "mapserver.v1.MapService", "mapserver.v1.LocalizationService",
      "mapserver.v1.PlanningService", "mapserver.v1.AdminService"};
  return kServices;
}

// A deadline and the admin token.
void SetDeadline(grpc::ClientContext* context) {
  context->set_deadline(std::chrono::system_clock::now() + kCallTimeout);
  context->AddMetadata("authorization", std::string("Bearer ") + kTestAdminToken);
}

class RunningServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto server = ServerProcess::Start(temp_.path(), TestServerConfig(temp_.File("data")));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    channel_ = grpc::CreateChannel(server_->grpc_target(), grpc::InsecureChannelCredentials());
  }

  void TearDown() override {
    // Always: a failed assertion must not leave a server running.
    if (server_ != nullptr) server_->process().Kill();
  }

  testdata::TempDir temp_;
  std::unique_ptr<ServerProcess> server_;
  std::shared_ptr<grpc::Channel> channel_;
};

TEST_F(RunningServerTest, PrintsBothBoundPortsOnOneLine) {
  EXPECT_GT(server_->grpc_port(), 0);
  EXPECT_GT(server_->http_port(), 0);
  EXPECT_NE(server_->grpc_port(), server_->http_port());
  EXPECT_EQ(server_->listening_line(),
            "mapserver listening grpc=127.0.0.1:" + std::to_string(server_->grpc_port()) +
                " http=127.0.0.1:" + std::to_string(server_->http_port()));
}

TEST_F(RunningServerTest, CreatesTheDataDir) {
  EXPECT_TRUE(std::filesystem::is_directory(temp_.File("data")));
}

TEST_F(RunningServerTest, HealthCheckIsServingOverallAndForEveryService) {
  auto stub = health_v1::Health::NewStub(channel_);
  std::vector<std::string> services = {""};
  services.insert(services.end(), MapserverServices().begin(), MapserverServices().end());
  for (const std::string& service : services) {
    grpc::ClientContext context;
    SetDeadline(&context);
    health_v1::HealthCheckRequest request;
    request.set_service(service);
    health_v1::HealthCheckResponse response;
    const grpc::Status status = stub->Check(&context, request, &response);
    ASSERT_TRUE(status.ok()) << "'" << service << "': " << status.error_message();
    EXPECT_EQ(response.status(), health_v1::HealthCheckResponse::SERVING) << "'" << service << "'";
  }
}

TEST_F(RunningServerTest, HealthCheckOfUnknownServiceIsNotFound) {
  auto stub = health_v1::Health::NewStub(channel_);
  grpc::ClientContext context;
  SetDeadline(&context);
  health_v1::HealthCheckRequest request;
  request.set_service("mapserver.v1.NoSuchService");
  health_v1::HealthCheckResponse response;
  EXPECT_EQ(stub->Check(&context, request, &response).error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(RunningServerTest, MapClientReportsServing) {
  auto client = MapClient::Connect(server_->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(client.ok()) << client.status().ToString();
  auto overall = client->Health();
  ASSERT_TRUE(overall.ok()) << overall.status().ToString();
  EXPECT_EQ(*overall, HealthState::kServing);
  auto ingest = client->Health("mapserver.v1.IngestService");
  ASSERT_TRUE(ingest.ok()) << ingest.status().ToString();
  EXPECT_EQ(*ingest, HealthState::kServing);
  auto unknown = client->Health("mapserver.v1.NoSuchService");
  ASSERT_TRUE(unknown.ok()) << unknown.status().ToString();
  EXPECT_EQ(*unknown, HealthState::kServiceUnknown);
}

TEST_F(RunningServerTest, ReflectionListsTheServicesAndServesTheirFiles) {
  auto stub = reflection::ServerReflection::NewStub(channel_);
  grpc::ClientContext context;
  SetDeadline(&context);
  auto stream = stub->ServerReflectionInfo(&context);

  reflection::ServerReflectionRequest list;
  list.set_list_services("*");
  ASSERT_TRUE(stream->Write(list));
  reflection::ServerReflectionResponse listed;
  ASSERT_TRUE(stream->Read(&listed));
  ASSERT_TRUE(listed.has_list_services_response()) << listed.DebugString();
  std::set<std::string> names;
  for (const auto& service : listed.list_services_response().service()) {
    names.insert(service.name());
  }
  for (const std::string& service : MapserverServices()) {
    EXPECT_EQ(names.count(service), 1u) << service;
  }
  EXPECT_EQ(names.count("grpc.health.v1.Health"), 1u);

  // The descriptors are there too, so tools like grpcurl can build requests.
  for (const std::string& service : MapserverServices()) {
    reflection::ServerReflectionRequest file;
    file.set_file_containing_symbol(service);
    ASSERT_TRUE(stream->Write(file));
    reflection::ServerReflectionResponse described;
    ASSERT_TRUE(stream->Read(&described));
    ASSERT_TRUE(described.has_file_descriptor_response()) << service << described.DebugString();
    bool defined = false;
    for (const std::string& bytes : described.file_descriptor_response().file_descriptor_proto()) {
      google::protobuf::FileDescriptorProto descriptor;
      ASSERT_TRUE(descriptor.ParseFromString(bytes));
      for (const auto& defined_service : descriptor.service()) {
        if (descriptor.package() + "." + defined_service.name() == service) defined = true;
      }
    }
    EXPECT_TRUE(defined) << service;
  }

  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

TEST_F(RunningServerTest, HttpHealthzAndReadyzAnswer200) {
  httplib::Client http("127.0.0.1", server_->http_port());
  http.set_connection_timeout(std::chrono::seconds(5));
  http.set_read_timeout(std::chrono::seconds(5));
  auto healthz = http.Get("/healthz");
  ASSERT_TRUE(healthz) << httplib::to_string(healthz.error());
  EXPECT_EQ(healthz->status, 200);
  EXPECT_EQ(healthz->body, "ok");
  auto readyz = http.Get("/readyz");
  ASSERT_TRUE(readyz) << httplib::to_string(readyz.error());
  EXPECT_EQ(readyz->status, 200);
  auto missing = http.Get("/no-such-page");
  ASSERT_TRUE(missing) << httplib::to_string(missing.error());
  EXPECT_EQ(missing->status, 404);
}

// The implemented RPCs answer bad requests with a status naming the field, and the server stays up.
TEST_F(RunningServerTest, BadRequestsGetStatusesNamingTheField) {
  const auto expect = [](const grpc::Status& status, grpc::StatusCode code, const std::string& text) {
    EXPECT_EQ(status.error_code(), code) << status.error_message();
    EXPECT_NE(status.error_message().find(text), std::string::npos) << status.error_message();
  };
  {
    auto stub = v1::MapService::NewStub(channel_);
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::GetRegionResponse response;
    expect(stub->GetRegion(&context, {}, &response), grpc::StatusCode::INVALID_ARGUMENT, "map_id");
  }
  {
    auto stub = v1::LocalizationService::NewStub(channel_);
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::PoseEstimate response;
    expect(stub->GetPose(&context, {}, &response), grpc::StatusCode::INVALID_ARGUMENT, "robot_id");
  }
  {
    auto stub = v1::IngestService::NewStub(channel_);
    grpc::ClientContext context;
    SetDeadline(&context);
    auto stream = stub->Ingest(&context);
    v1::IngestRequest request;
    request.mutable_session_start()->set_robot_id("robot1");
    request.mutable_session_start()->set_map_id("nosuchmap");
    stream->Write(request);  // may fail once the server has finished the call; Finish tells
    stream->WritesDone();
    v1::IngestResponse response;
    EXPECT_FALSE(stream->Read(&response));
    expect(stream->Finish(), grpc::StatusCode::NOT_FOUND, "nosuchmap");
  }
  {
    auto stub = v1::IngestService::NewStub(channel_);
    grpc::ClientContext context;
    SetDeadline(&context);
    auto stream = stub->Ingest(&context);
    v1::IngestRequest request;
    request.mutable_frame()->set_seq(1);  // no SessionStart first: FAILED_PRECONDITION, as ingest.proto says
    stream->Write(request);
    stream->WritesDone();
    v1::IngestResponse response;
    EXPECT_FALSE(stream->Read(&response));
    expect(stream->Finish(), grpc::StatusCode::FAILED_PRECONDITION, "session_start");
  }
  {
    auto stub = v1::MapService::NewStub(channel_);
    grpc::ClientContext context;
    SetDeadline(&context);
    v1::StreamChangesRequest request;
    request.set_map_id("nosuchmap");
    auto reader = stub->StreamChanges(&context, request);
    v1::BlockChange change;
    EXPECT_FALSE(reader->Read(&change));
    expect(reader->Finish(), grpc::StatusCode::NOT_FOUND, "nosuchmap");
  }
  // Still serving.
  auto admin = v1::AdminService::NewStub(channel_);
  grpc::ClientContext context;
  SetDeadline(&context);
  v1::ListMapsResponse maps;
  EXPECT_TRUE(admin->ListMaps(&context, {}, &maps).ok());
}

TEST_F(RunningServerTest, SigtermExitsZeroAndLogsTheShutdown) {
  auto exit = server_->Stop(SIGTERM);
  ASSERT_TRUE(exit.ok()) << exit.status().ToString();
  EXPECT_TRUE(exit->ExitedWith(0)) << exit->ToString();
  const std::string log = server_->process().Stderr();
  EXPECT_NE(log.find("received SIGTERM"), std::string::npos) << log;
  EXPECT_NE(log.find("shut down cleanly"), std::string::npos) << log;
}

TEST_F(RunningServerTest, SigintExitsZero) {
  auto exit = server_->Stop(SIGINT);
  ASSERT_TRUE(exit.ok()) << exit.status().ToString();
  EXPECT_TRUE(exit->ExitedWith(0)) << exit->ToString();
}

// A long-lived call (a health Watch) must neither keep the server from exiting nor miss that
// the server stops serving.
TEST_F(RunningServerTest, SigtermWithAnOpenStreamReportsNotServingAndExits) {
  auto stub = health_v1::Health::NewStub(channel_);
  grpc::ClientContext context;
  SetDeadline(&context);
  health_v1::HealthCheckRequest request;
  auto watch = stub->Watch(&context, request);
  health_v1::HealthCheckResponse response;
  ASSERT_TRUE(watch->Read(&response));
  EXPECT_EQ(response.status(), health_v1::HealthCheckResponse::SERVING);

  ASSERT_TRUE(server_->process().Signal(SIGTERM).ok());
  bool saw_not_serving = false;
  while (watch->Read(&response)) {
    if (response.status() == health_v1::HealthCheckResponse::NOT_SERVING) saw_not_serving = true;
  }
  EXPECT_TRUE(saw_not_serving);
  watch->Finish();  // cancelled or unavailable: the server went away
  auto exit = server_->process().Wait(kExitTimeout);
  ASSERT_TRUE(exit.ok()) << exit.status().ToString();
  EXPECT_TRUE(exit->ExitedWith(0)) << exit->ToString();
}

TEST_F(RunningServerTest, ASecondServerOnTheSamePortsFailsToStart) {
  const auto start_second = [](const std::string& grpc, const std::string& http) {
    testdata::TempDir other;
    const std::string config = "{\"data_dir\": \"" + other.File("data") +
                               "\", \"grpc\": {\"port\": " + grpc +
                               "}, \"http\": {\"port\": " + http + "}}";
    return ServerProcess::Start(other.path(), config);
  };
  const std::string grpc_port = std::to_string(server_->grpc_port());
  const std::string http_port = std::to_string(server_->http_port());
  for (const auto& [grpc, http, what] : {std::tuple{grpc_port, std::string("0"), "grpc:"},
                                         std::tuple{std::string("0"), http_port, "http:"}}) {
    auto second = start_second(grpc, http);
    ASSERT_FALSE(second.ok()) << what;
    const std::string& message = second.status().message();
    EXPECT_NE(message.find("exit code 1"), std::string::npos) << message;
    EXPECT_NE(message.find(std::string(what) + " cannot listen"), std::string::npos) << message;
  }
  // The first server is unharmed.
  auto client = MapClient::Connect(server_->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(client.ok());
  auto state = client->Health();
  ASSERT_TRUE(state.ok()) << state.status().ToString();
  EXPECT_EQ(*state, HealthState::kServing);
}

}  // namespace
}  // namespace mapserver::integration

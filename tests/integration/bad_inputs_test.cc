// A table of bad inputs against the real `mapserver` and `mapctl` binaries, grouped by interface
// (the gRPC services, the HTTP API, the config file, the data directory, mapctl). Each case
// sends one bad input and asserts the status (gRPC code, HTTP status and error code, or exit
// code) and a substring of the message, normally the field's or key's name; after each group
// the server must still answer a health check and a region query. With the environment variable
// MAPSERVER_BAD_INPUTS_TABLE=FILE the answers as received (not the expectations) are written to
// FILE as Markdown: docs/bad-inputs.md is that table.
//
// Frames are small synthetic walls (labelled synthetic): what matters is the refusal, not the
// scene. A row marked `// FINDING:` keeps an answer that looks wrong as its expectation, so that
// the table says what the server does today.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <regex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>
#include <zstd.h>

#include "client/map_client.h"
#include "mapserver/v1/admin.grpc.pb.h"
#include "mapserver/v1/ingest.grpc.pb.h"
#include "mapserver/v1/localization.grpc.pb.h"
#include "mapserver/v1/map.grpc.pb.h"
#include "mapserver/v1/planning.grpc.pb.h"
#include "common/point_codec.h"
#include "common/scan.h"
#include "tests/integration/expect_serving.h"
#include "tests/integration/raw_grpc.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/raw_http.h"
#include "tests/testdata/testdata.h"

namespace mapserver::integration {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

namespace fs = std::filesystem;
namespace v1 = ::mapserver::v1;
using nlohmann::json;

constexpr auto kCallTimeout = std::chrono::seconds(20);
// The server's limits in these tests (small, so that the limits themselves can be hit).
constexpr int kMaxPointsPerFrame = 5000;
constexpr int kMaxMessageBytes = 1 << 20;
constexpr int kMaxRegionCells = 100;
// Messages longer than this are cut in the Markdown table.
constexpr size_t kTableMessageChars = 160;

constexpr char kIngest[] = "/mapserver.v1.IngestService/Ingest";
constexpr char kGetRegion[] = "/mapserver.v1.MapService/GetRegion";
constexpr char kGetCostmap[] = "/mapserver.v1.MapService/GetCostmap";
constexpr char kStreamChanges[] = "/mapserver.v1.MapService/StreamChanges";
constexpr char kExportMap[] = "/mapserver.v1.MapService/ExportMap";
constexpr char kCreateMap[] = "/mapserver.v1.AdminService/CreateMap";
constexpr char kDeleteMap[] = "/mapserver.v1.AdminService/DeleteMap";
constexpr char kRegisterRobot[] = "/mapserver.v1.AdminService/RegisterRobot";
constexpr char kListRobots[] = "/mapserver.v1.AdminService/ListRobots";
constexpr char kRotateRobotToken[] = "/mapserver.v1.AdminService/RotateRobotToken";
constexpr char kRevokeRobot[] = "/mapserver.v1.AdminService/RevokeRobot";
constexpr char kPlanRoute[] = "/mapserver.v1.PlanningService/PlanRoute";
constexpr char kGetPose[] = "/mapserver.v1.LocalizationService/GetPose";
constexpr char kStreamPoses[] = "/mapserver.v1.LocalizationService/StreamPoses";

// A length-delimited field whose length runs past the end of the message.
const std::string kGarbage = std::string("\x0a\xff\xff\xff\x0f", 5) + "abc";
// Field 1 (map_id of GetRegionRequest and CreateMapRequest) holding the bytes 'a', 0xff, 'b':
// not UTF-8, which proto3 strings must be.
const std::string kInvalidUtf8MapId = std::string("\x0a\x03" "a\xff" "b", 5);

// --- What the server answered, and the table of it ---

// A status as the interface names it ("INVALID_ARGUMENT", "400 INVALID_ARGUMENT", "exit code
// 2", "rejected (ack)", ...) and the message as received.
struct Answer {
  std::string status;
  std::string message;
};

struct Case {
  std::string bad_input;  // Markdown: what is bad, and the call that sends it
  std::function<Answer()> send;
  std::string expected_status;
  std::string expected_text;  // a substring of the message
};

const std::vector<std::string>& GroupOrder() {
  static const std::vector<std::string> kOrder = {
      "gRPC IngestService", "gRPC MapService",  "gRPC AdminService", "gRPC PlanningService / LocalizationService",
      "HTTP query API",     "HTTP admin API",   "Config file",       "Data directory",
      "mapctl"};
  return kOrder;
}

// The rows of every group run so far in this process: (bad input, answer cell).
std::map<std::string, std::vector<std::pair<std::string, std::string>>>& TableRows() {
  static std::map<std::string, std::vector<std::pair<std::string, std::string>>> rows;
  return rows;
}

// `text` for a Markdown code span in a table cell: cut to kTableMessageChars bytes, control and
// non-ASCII bytes as \xNN, '|' escaped, backquotes as quotes.
std::string CodeSpanText(const std::string& text) {
  const bool cut = text.size() > kTableMessageChars;
  std::string out;
  for (const char c : cut ? text.substr(0, kTableMessageChars) : text) {
    const auto byte = static_cast<unsigned char>(c);
    if (c == '\n' || c == '\r' || c == '\t') {
      out.push_back(' ');
    } else if (byte < 0x20 || byte >= 0x7f) {
      char hex[8];
      std::snprintf(hex, sizeof(hex), "\\x%02x", byte);
      out += hex;
    } else if (c == '|') {
      out += "\\|";
    } else if (c == '`') {
      out.push_back('\'');
    } else {
      out.push_back(c);
    }
  }
  if (cut) out += " ...";
  return out;
}

std::string AnswerCell(const Answer& answer) {
  std::string cell = "**" + answer.status + "**";
  cell += answer.message.empty() ? std::string(" (no message)") : " `" + CodeSpanText(answer.message) + "`";
  return cell;
}

// Writes every group recorded so far to $MAPSERVER_BAD_INPUTS_TABLE, when set.
void WriteTable() {
  const char* path = std::getenv("MAPSERVER_BAD_INPUTS_TABLE");
  if (path == nullptr || *path == '\0') return;
  std::ofstream out(path, std::ios::trunc);
  for (const std::string& group : GroupOrder()) {
    const auto it = TableRows().find(group);
    if (it == TableRows().end()) continue;
    out << "### " << group << "\n\n| bad input | answer |\n|---|---|\n";
    for (const auto& [bad_input, answer] : it->second) out << "| " << bad_input << " | " << answer << " |\n";
    out << "\n";
  }
  EXPECT_TRUE(out.good()) << "cannot write " << path;
}

std::string CodeName(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::OK: return "OK";
    case grpc::StatusCode::CANCELLED: return "CANCELLED";
    case grpc::StatusCode::UNKNOWN: return "UNKNOWN";
    case grpc::StatusCode::INVALID_ARGUMENT: return "INVALID_ARGUMENT";
    case grpc::StatusCode::DEADLINE_EXCEEDED: return "DEADLINE_EXCEEDED";
    case grpc::StatusCode::NOT_FOUND: return "NOT_FOUND";
    case grpc::StatusCode::ALREADY_EXISTS: return "ALREADY_EXISTS";
    case grpc::StatusCode::PERMISSION_DENIED: return "PERMISSION_DENIED";
    case grpc::StatusCode::RESOURCE_EXHAUSTED: return "RESOURCE_EXHAUSTED";
    case grpc::StatusCode::FAILED_PRECONDITION: return "FAILED_PRECONDITION";
    case grpc::StatusCode::ABORTED: return "ABORTED";
    case grpc::StatusCode::OUT_OF_RANGE: return "OUT_OF_RANGE";
    case grpc::StatusCode::UNIMPLEMENTED: return "UNIMPLEMENTED";
    case grpc::StatusCode::INTERNAL: return "INTERNAL";
    case grpc::StatusCode::UNAVAILABLE: return "UNAVAILABLE";
    case grpc::StatusCode::DATA_LOSS: return "DATA_LOSS";
    case grpc::StatusCode::UNAUTHENTICATED: return "UNAUTHENTICATED";
    default: break;
  }
  return "code " + std::to_string(static_cast<int>(code));
}

Answer GrpcAnswer(const grpc::Status& status) { return {CodeName(status.error_code()), status.error_message()}; }

void ReplaceAll(std::string* text, const std::string& from, const std::string& to) {
  if (from.empty()) return;
  for (size_t at = text->find(from); at != std::string::npos; at = text->find(from, at + to.size())) {
    text->replace(at, from.size(), to);
  }
}

// The first non-empty line of `text`.
std::string FirstLine(const std::string& text) {
  size_t start = 0;
  while (start < text.size()) {
    const size_t end = std::min(text.find('\n', start), text.size());
    std::string line = text.substr(start, end - start);
    if (line.find_first_not_of(" \t\r") != std::string::npos) return line;
    start = end + 1;
  }
  return "";
}

// The last "[error]" or "[critical]" line of a mapserver log without its time stamp and level
// ("[2026-12-20 10:00:00.000] [error] bad configuration: ..." -> "bad configuration: ..."); the
// last non-empty line when there is none.
std::string ErrorLine(const std::string& log) {
  std::string found, last;
  size_t start = 0;
  while (start < log.size()) {
    const size_t end = std::min(log.find('\n', start), log.size());
    const std::string line = log.substr(start, end - start);
    if (line.find_first_not_of(" \t\r") != std::string::npos) last = line;
    for (const char* level : {"] [error] ", "] [critical] "}) {
      if (const size_t at = line.find(level); at != std::string::npos) found = line.substr(at + std::strlen(level));
    }
    start = end + 1;
  }
  return found.empty() ? last : found;
}

template <typename Message, typename Edit>
Message With(Message message, Edit edit) {
  edit(message);
  return message;
}

void SetIdentity(v1::Transform* t) {
  t->mutable_translation_m();
  t->mutable_rotation()->set_w(1.0);
}

void SetBox(v1::Box3* box, double min_x, double min_y, double min_z, double max_x, double max_y, double max_z) {
  box->mutable_min_m()->set_x(min_x);
  box->mutable_min_m()->set_y(min_y);
  box->mutable_min_m()->set_z(min_z);
  box->mutable_max_m()->set_x(max_x);
  box->mutable_max_m()->set_y(max_y);
  box->mutable_max_m()->set_z(max_z);
}

// A synthetic frame: a 2 m x 2 m wall 5 m ahead of `n` points, with the map pose provided
// (identity), so that a good one lands in the map.
v1::ScanFrame SyntheticFrame(uint64_t seq, size_t n = 400) {
  std::vector<PointXYZI> points;
  const auto side = static_cast<size_t>(std::ceil(std::sqrt(static_cast<double>(n))));
  for (size_t i = 0; i < n; ++i) {
    points.push_back({5.0f, static_cast<float>(i % side) * 0.1f - 1.0f, static_cast<float>(i / side) * 0.1f - 1.0f,
                      0.5f});
  }
  v1::ScanFrame frame;
  frame.set_seq(seq);
  frame.set_timestamp_s(100.0 + 0.1 * static_cast<double>(seq));
  frame.set_point_count(static_cast<uint32_t>(points.size()));
  frame.set_points(std::string(reinterpret_cast<const char*>(points.data()), points.size() * sizeof(PointXYZI)));
  SetIdentity(frame.mutable_t_odom_base());
  SetIdentity(frame.mutable_t_base_sensor());
  SetIdentity(frame.mutable_t_map_sensor());
  return frame;
}

void SetFloat(v1::ScanFrame* frame, size_t offset, float value) {
  std::string bytes = frame->points();
  std::memcpy(bytes.data() + offset, &value, sizeof(value));
  frame->set_points(bytes);
}

// The frame's float32 points re-encoded as the client's encoding `name` (common/point_codec.h).
void Encode(v1::ScanFrame* frame, std::string_view name) {
  std::vector<PointXYZI> points(frame->point_count());
  std::memcpy(points.data(), frame->points().data(), points.size() * sizeof(PointXYZI));
  StatusOr<EncodedPoints> e = EncodePoints(points, *PointEncodingOfName(name));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  frame->set_point_encoding(static_cast<v1::PointEncoding>(static_cast<int>(e->layout)));
  frame->set_points_compression(static_cast<v1::PointCompression>(static_cast<int>(e->compression)));
  frame->set_point_step_m(e->point_step_m);
  frame->set_intensity_step(e->intensity_step);
  frame->set_points(e->bytes);
}

// One zstd frame of `raw`; without `with_size` its header does not state the content size (as a
// streamed frame), so only decompressing tells it.
std::string ZstdOf(const std::string& raw, bool with_size) {
  ZSTD_CCtx* cctx = ZSTD_createCCtx();
  static_cast<void>(ZSTD_CCtx_setParameter(cctx, ZSTD_c_contentSizeFlag, with_size ? 1 : 0));
  std::string out(ZSTD_compressBound(raw.size()), '\0');
  const size_t n = ZSTD_compress2(cctx, out.data(), out.size(), raw.data(), raw.size());
  ZSTD_freeCCtx(cctx);
  out.resize(ZSTD_isError(n) ? 0 : n);
  return out;
}

void Prepare(grpc::ClientContext* context, const std::string& token) { PrepareContext(context, token, kCallTimeout); }

// `body` of a chunked HTTP answer without its chunk framing.
std::string Dechunked(const std::string& body) {
  std::string out;
  size_t at = 0;
  while (at < body.size()) {
    const size_t line_end = body.find("\r\n", at);
    if (line_end == std::string::npos) break;
    const size_t size = std::strtoul(body.substr(at, line_end - at).c_str(), nullptr, 16);
    if (size == 0) break;
    out += body.substr(line_end + 2, size);
    at = line_end + 2 + size + 2;
  }
  return out;
}

std::string Lowercase(std::string text) {
  for (char& c : text) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return text;
}

// A base config for these tests as JSON: free ports, the test tokens, small limits, the
// all-static estimator (no model to load: the refusals are what is tested).
json BaseConfig(const std::string& data_dir) {
  return {
      {"data_dir", data_dir},
      {"grpc", {{"listen_address", "127.0.0.1"}, {"port", 0}, {"shutdown_grace_s", 2.0},
                {"max_message_bytes", kMaxMessageBytes}}},
      {"http", {{"listen_address", "127.0.0.1"}, {"port", 0}}},
      {"log", {{"level", "info"}}},
      {"auth", {{"admin_token", kTestAdminToken}, {"viewer_tokens", json::array({kTestViewerToken})}}},
      {"limits", {{"max_points_per_frame", kMaxPointsPerFrame}, {"max_region_cells", kMaxRegionCells}}},
      {"dynamics", {{"estimator", "all-static"}}},
  };
}

// A self-signed certificate and its key for 127.0.0.1, made with the openssl command line.
bool MakeCertificate(const std::string& cert_path, const std::string& key_path) {
  const std::string command = "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=localhost "
                              "-addext subjectAltName=IP:127.0.0.1 -keyout " + key_path + " -out " + cert_path +
                              " >/dev/null 2>&1";
  return std::system(command.c_str()) == 0;
}

class BadInputsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto server = ServerProcess::Start(temp_.path(), BaseConfig(temp_.File("data")).dump(2));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    channel_ = grpc::CreateChannel(server_->grpc_target(), grpc::InsecureChannelCredentials());
    auto admin = MapClient::Connect(server_->grpc_target(), WithToken(kTestAdminToken));
    ASSERT_TRUE(admin.ok()) << admin.status().ToString();
    admin_ = std::make_unique<MapClient>(std::move(*admin));
    // "street" and "yard" with origins, "blank" without one (it waits for a GNSS fix).
    for (const auto& [map_id, lat_deg] : {std::pair<std::string, double>{"street", 49.0}, {"yard", 49.1}}) {
      MapSpec spec;
      spec.map_id = map_id;
      spec.origin = Geodetic{lat_deg, 8.4, 110.0};
      auto created = admin_->CreateMap(spec);
      ASSERT_TRUE(created.ok()) << created.status().ToString();
    }
    MapSpec blank;
    blank.map_id = "blank";
    ASSERT_TRUE(admin_->CreateMap(blank).ok());
    car1_token_ = Register("car1", "street", RobotRole::kMapper);
    car2_token_ = Register("car2", "street", RobotRole::kMapper);
    display_token_ = Register("display1", "street", RobotRole::kViewer);
    yardbot_token_ = Register("yardbot", "yard", RobotRole::kMapper);
  }

  void TearDown() override {
    if (server_ != nullptr) server_->process().Kill();
  }

  std::string Register(const std::string& robot_id, const std::string& map_id, RobotRole role) {
    auto token = admin_->RegisterRobot(robot_id, map_id, role);
    EXPECT_TRUE(token.ok()) << token.status().ToString();
    return token.ok() ? *token : std::string();
  }

  // One good frame each for car1 on "street" and yardbot on "yard", integrated: the maps have
  // cells (more than kMaxRegionCells) and both robots a pose.
  void Populate() {
    ASSERT_EQ(Ingest(car1_token_, "street", "car1", {SyntheticFrame(1)}).status, "durable (ack)");
    ASSERT_EQ(Ingest(yardbot_token_, "yard", "yardbot", {SyntheticFrame(1)}).status, "durable (ack)");
    auto viewer = MapClient::Connect(server_->grpc_target(), WithToken(kTestViewerToken));
    ASSERT_TRUE(viewer.ok());
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    for (const char* map_id : {"street", "yard"}) {
      RegionQuery q;
      q.map_id = map_id;
      q.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
      while (std::chrono::steady_clock::now() < deadline) {
        auto r = viewer->GetRegion(q);
        if (r.ok() && r->map_version >= 1) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
    }
    for (const char* robot_id : {"car1", "yardbot"}) {
      while (std::chrono::steady_clock::now() < deadline && !viewer->GetPose(robot_id).ok()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      ASSERT_TRUE(viewer->GetPose(robot_id).ok()) << robot_id << " has no pose";
    }
  }

  // Runs every case, expects its status and text, records the answers, then checks that the
  // server still serves.
  void RunGroup(const std::string& group, const std::vector<Case>& cases) {
    auto& rows = TableRows()[group];
    rows.clear();
    for (const Case& c : cases) {
      SCOPED_TRACE(group + ": " + c.bad_input);
      Answer answer = c.send();
      ReplaceAll(&answer.message, temp_.path(), "$TMP");
      ReplaceAll(&answer.message, testdata::DataDir(), "$MAPSERVER_DATA_DIR");
      EXPECT_EQ(answer.status, c.expected_status) << answer.message;
      EXPECT_NE(answer.message.find(c.expected_text), std::string::npos)
          << "expected \"" << c.expected_text << "\" in: " << answer.message;
      rows.emplace_back(c.bad_input, AnswerCell(answer));
    }
    std::printf("%s: %zu cases\n", group.c_str(), cases.size());
    WriteTable();
    ExpectStillServing(group);
  }

  void ExpectStillServing(const std::string& group) {
    SCOPED_TRACE("after the group " + group);
    EXPECT_FALSE(server_->process().Wait(std::chrono::milliseconds(1)).ok()) << "the server exited";
    ExpectServing(server_->grpc_target(), kTestViewerToken, "street");
    EXPECT_EQ(Http("GET", "/healthz", "").status, 200);
  }

  // --- gRPC ---

  // A unary call of `method` with `request` as raw bytes and `metadata` (an authorization
  // header from `token` when not empty).
  RawReply RawUnary(const std::string& method, const std::string& request, const std::string& token,
                    const std::vector<std::pair<std::string, std::string>>& metadata = {}) {
    grpc::ClientContext context;
    Prepare(&context, token);
    for (const auto& [key, value] : metadata) context.AddMetadata(key, value);
    return RawUnaryCall(channel_, method, request, &context);
  }

  Answer Unary(const std::string& method, const google::protobuf::Message& request, const std::string& token,
               const std::function<std::string(const std::string&)>& describe_ok = {}) {
    return AnswerOf(RawUnary(method, request.SerializeAsString(), token), describe_ok);
  }

  static Answer AnswerOf(const RawReply& reply, const std::function<std::string(const std::string&)>& describe_ok = {}) {
    if (!reply.status.ok()) return GrpcAnswer(reply.status);
    return {"OK", describe_ok ? describe_ok(reply.bytes) : std::string("(answered)")};
  }

  // A streaming call of `method` sending `messages` as raw bytes: the status it ends with.
  grpc::Status RawStream(const std::string& method, const std::vector<std::string>& messages,
                         const std::string& token) {
    grpc::ClientContext context;
    Prepare(&context, token);
    return RawStreamCall(channel_, method, messages, &context);
  }

  Answer Stream(const std::string& method, const std::vector<std::string>& messages, const std::string& token) {
    return GrpcAnswer(RawStream(method, messages, token));
  }

  // One ingest stream as (map, robot): SessionStart, the frames, every answer, WritesDone once
  // every frame is answered. A stream that ends in an error gives its status; else the ack of
  // the last frame: "durable (ack)" or "rejected (ack)" with the rejection as the message.
  Answer Ingest(const std::string& token, const std::string& map_id, const std::string& robot_id,
                const std::vector<v1::ScanFrame>& frames, std::shared_ptr<grpc::Channel> channel = nullptr) {
    auto stub = v1::IngestService::NewStub(channel != nullptr ? channel : channel_);
    grpc::ClientContext context;
    Prepare(&context, token);
    auto stream = stub->Ingest(&context);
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
    std::vector<v1::Ack> acks;
    v1::IngestResponse response;
    while (acks.size() < frames.size() && stream->Read(&response)) {
      if (response.has_ack()) acks.push_back(response.ack());
    }
    stream->WritesDone();
    while (stream->Read(&response)) {
      if (response.has_ack()) acks.push_back(response.ack());
    }
    const grpc::Status status = stream->Finish();
    if (!status.ok()) return GrpcAnswer(status);
    const uint64_t last_seq = frames.empty() ? 0 : frames.back().seq();
    for (auto ack = acks.rbegin(); ack != acks.rend(); ++ack) {
      if (ack->seq() != last_seq) continue;
      if (ack->durable()) return {ack->duplicate() ? "durable duplicate (ack)" : "durable (ack)", ack->rejection()};
      return {"rejected (ack)", ack->rejection()};
    }
    return {"OK", "stream ended without an ack of seq " + std::to_string(last_seq)};
  }

  // car1 streams one frame (seq 1, 100 points) edited by `edit`.
  Answer Frame(const std::function<void(v1::ScanFrame&)>& edit) {
    return Ingest(car1_token_, "street", "car1", {With(SyntheticFrame(1, 100), edit)});
  }

  static v1::GetRegionRequest RegionRequest(const std::string& map_id = "street") {
    v1::GetRegionRequest request;
    request.set_map_id(map_id);
    SetBox(request.mutable_box_map(), -10, -10, -10, 10, 10, 10);
    return request;
  }

  static std::string DescribeRegion(const std::string& bytes) {
    v1::GetRegionResponse response;
    if (!response.ParseFromString(bytes)) return "(not a GetRegionResponse)";
    return "cells=" + std::to_string(response.cells().count()) + " truncated=" +
           (response.truncated() ? "true" : "false") + " next_page_token=" +
           std::to_string(response.next_page_token().size()) + " bytes";
  }

  Answer Region(const std::function<void(v1::GetRegionRequest&)>& edit, const std::string& token = kTestViewerToken) {
    return Unary(kGetRegion, With(RegionRequest(), edit), token, DescribeRegion);
  }

  // The next_page_token of a first page of one cell over the whole of "street".
  std::string RegionPageToken() {
    const RawReply reply = RawUnary(kGetRegion, With(RegionRequest(), [](v1::GetRegionRequest& r) {
                                      SetBox(r.mutable_box_map(), -1e9, -1e9, -1e9, 1e9, 1e9, 1e9);
                                      r.set_max_cells(1);
                                    }).SerializeAsString(),
                                    kTestViewerToken);
    v1::GetRegionResponse response;
    EXPECT_TRUE(reply.status.ok() && response.ParseFromString(reply.bytes) && response.truncated())
        << reply.status.error_message();
    return response.next_page_token();
  }

  Answer Costmap(const std::function<void(v1::GetCostmapRequest&)>& edit) {
    v1::GetCostmapRequest request;
    request.set_map_id("street");
    request.mutable_box_map()->mutable_min_m()->set_x(-5);
    request.mutable_box_map()->mutable_min_m()->set_y(-5);
    request.mutable_box_map()->mutable_max_m()->set_x(5);
    request.mutable_box_map()->mutable_max_m()->set_y(5);
    request.set_z_min_m(-2);
    request.set_z_max_m(2);
    edit(request);
    return Unary(kGetCostmap, request, kTestViewerToken, [](const std::string&) { return "(a grid)"; });
  }

  Answer CreateMap(const std::function<void(v1::CreateMapRequest&)>& edit, const std::string& token = kTestAdminToken) {
    v1::CreateMapRequest request;
    request.set_map_id("newmap");
    request.mutable_origin()->set_lat_deg(49.0);
    request.mutable_origin()->set_lon_deg(8.4);
    edit(request);
    return Unary(kCreateMap, request, token, [](const std::string&) { return "(created)"; });
  }

  Answer RegisterRobot(const std::function<void(v1::RegisterRobotRequest&)>& edit) {
    v1::RegisterRobotRequest request;
    request.set_robot_id("newbot");
    request.set_map_id("street");
    request.set_role(v1::ROBOT_ROLE_MAPPER);
    edit(request);
    return Unary(kRegisterRobot, request, kTestAdminToken, [](const std::string&) { return "(registered)"; });
  }

  Answer PlanRoute(const std::function<void(v1::PlanRouteRequest&)>& edit) {
    v1::PlanRouteRequest request;
    request.set_map_id("street");
    request.set_mode(v1::TRAVEL_MODE_VEHICLE);
    request.mutable_start()->mutable_position_map_m()->set_x(0);
    request.mutable_goal()->mutable_position_map_m()->set_x(10);
    edit(request);
    return Unary(kPlanRoute, request, kTestViewerToken, [](const std::string&) { return "(a route)"; });
  }

  Answer GetPose(const std::function<void(v1::GetPoseRequest&)>& edit, const std::string& token = kTestViewerToken) {
    v1::GetPoseRequest request;
    request.set_robot_id("car1");
    edit(request);
    return Unary(kGetPose, request, token, [](const std::string& bytes) {
      v1::PoseEstimate pose;
      pose.ParseFromString(bytes);
      return "a pose of " + pose.robot_id() + " at " + std::to_string(pose.timestamp_s()) + " s";
    });
  }

  // --- HTTP over a raw socket: exactly the bytes written here go out ---

  struct HttpReply {
    int status = 0;
    std::string body;
  };

  HttpReply HttpText(const std::string& request_text) {
    const std::string answer = testdata::RawRequest(server_->http_port(), request_text, kCallTimeout);
    HttpReply reply;
    reply.status = testdata::StatusOf(answer);
    const size_t end = answer.find("\r\n\r\n");
    if (end == std::string::npos) return reply;
    reply.body = answer.substr(end + 4);
    if (Lowercase(answer.substr(0, end)).find("transfer-encoding: chunked") != std::string::npos) {
      reply.body = Dechunked(reply.body);
    }
    return reply;
  }

  HttpReply Http(const std::string& method, const std::string& target, const std::string& token,
                 const std::string& body = "", const std::string& extra_headers = "") {
    std::string text = method + " " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n";
    if (!token.empty()) text += "Authorization: Bearer " + token + "\r\n";
    text += extra_headers;
    if (method == "POST" || !body.empty()) {
      text += "Content-Type: application/json\r\nContent-Length: " + std::to_string(body.size()) + "\r\n";
    }
    text += "\r\n";
    text += body;
    return HttpText(text);
  }

  // "400 INVALID_ARGUMENT" and the message of a JSON error answer; for other answers the
  // status and the body (region answers summarised: count, truncated).
  static Answer HttpAnswerOf(const HttpReply& reply) {
    if (reply.status == 0) return {"no answer", reply.body};
    const json body = json::parse(reply.body, nullptr, /*allow_exceptions=*/false);
    const std::string status = std::to_string(reply.status);
    if (body.is_object() && body.contains("error") && body["error"].is_object()) {
      return {status + " " + body["error"].value("code", std::string("?")),
              body["error"].value("message", std::string())};
    }
    if (body.is_object() && body.contains("created_timestamp_s")) {  // a MapInfo: without its time
      json info = body;
      info.erase("created_timestamp_s");
      return {status, info.dump()};
    }
    if (body.is_object() && body.contains("truncated") && body.contains("count")) {
      return {status, "count=" + body["count"].dump() + " truncated=" + body["truncated"].dump() +
                          (body.contains("next_page_token") ? " next_page_token=(set)" : "")};
    }
    return {status, reply.body};
  }

  Answer Get(const std::string& target, const std::string& token = kTestViewerToken,
             const std::string& extra_headers = "") {
    return HttpAnswerOf(Http("GET", target, token, "", extra_headers));
  }

  Answer PostMap(const std::string& body, const std::string& token = kTestAdminToken,
                 const std::string& target = "/api/v1/maps") {
    return HttpAnswerOf(Http("POST", target, token, body));
  }

  // --- Processes ---

  // Starts mapserver with `args`: "started" (then killed) with its listening line, or how it
  // ended with the error line of its log.
  Answer RunServer(const std::vector<std::string>& args) {
    const std::string stderr_path = temp_.File("server-" + std::to_string(++runs_) + ".stderr");
    auto child = ChildProcess::Start(BinPath("mapserver"), args, stderr_path);
    if (!child.ok()) return {"not started", child.status().ToString()};
    auto line = (*child)->ReadLine(kStartTimeout);
    if (line.ok()) {
      (*child)->Kill();
      // Free ports differ from run to run; an error the server logged and went on after says more.
      const std::string logged = ErrorLine((*child)->Stderr());
      return {"started", (*child)->Stderr().find("] [error] ") != std::string::npos
                             ? logged
                             : std::regex_replace(*line, std::regex(":[0-9]+"), ":PORT")};
    }
    auto exit = (*child)->Wait(kExitTimeout);
    if (!exit.ok()) return {"no exit", exit.status().ToString()};
    return {exit->ToString(), ErrorLine((*child)->Stderr())};
  }

  // mapserver --config FILE (with `config_text` in FILE) plus `extra_args`.
  Answer RunServerWithConfig(const std::string& config_text, const std::vector<std::string>& extra_args = {}) {
    const std::string path = temp_.File("bad-config.json");
    EXPECT_TRUE(testdata::WriteFile(path, config_text).ok());
    std::vector<std::string> args = {"--config", path};
    args.insert(args.end(), extra_args.begin(), extra_args.end());
    return RunServer(args);
  }

  // The base config of a fresh data dir, edited by `edit`.
  Answer RunServerWithEdit(const std::function<void(json&)>& edit) {
    json config = BaseConfig(temp_.File("fresh-" + std::to_string(runs_ + 1)));
    edit(config);
    return RunServerWithConfig(config.dump(2));
  }

  // mapctl `args` against the test server (unless `args` names a --server) with `token`.
  Answer Mapctl(std::vector<std::string> args, const std::string& token = kTestAdminToken) {
    if (std::find(args.begin(), args.end(), "--server") == args.end()) {
      args.push_back("--server");
      args.push_back(server_->grpc_target());
    }
    if (!token.empty()) {
      args.push_back("--token");
      args.push_back(token);
    }
    auto result = RunProcess(BinPath("mapctl"), args, temp_.path(), std::chrono::seconds(60));
    if (!result.ok()) return {"no exit", result.status().ToString()};
    return {result->exit.ToString(), FirstLine(result->stderr_text)};
  }

  testdata::TempDir temp_;
  std::unique_ptr<ServerProcess> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<MapClient> admin_;
  std::string car1_token_, car2_token_, display_token_, yardbot_token_;
  int runs_ = 0;
};

TEST_F(BadInputsTest, GrpcIngestService) {
  v1::IngestRequest start;
  start.mutable_session_start()->set_robot_id("car1");
  start.mutable_session_start()->set_map_id("street");
  v1::IngestRequest frame;
  *frame.mutable_frame() = SyntheticFrame(1, 100);
  const std::string start_bytes = start.SerializeAsString();
  const std::string frame_bytes = frame.SerializeAsString();
  const std::vector<v1::ScanFrame> one = {SyntheticFrame(1, 100)};
  RunGroup(
      "gRPC IngestService",
      {
          {"a `ScanFrame` before any `SessionStart` (`Ingest`)",
           [&] { return Stream(kIngest, {frame_bytes}, car1_token_); }, "FAILED_PRECONDITION",
           "session_start: the first message"},
          {"a second `SessionStart` on the same stream (`Ingest`)",
           [&] { return Stream(kIngest, {start_bytes, start_bytes}, car1_token_); }, "FAILED_PRECONDITION",
           "session_start: a stream has one SessionStart"},
          {"an `IngestRequest` with neither frame nor `SessionStart` after the start (`Ingest`)",
           [&] { return Stream(kIngest, {start_bytes, v1::IngestRequest().SerializeAsString()}, car1_token_); },
           "FAILED_PRECONDITION", "frame: expected a ScanFrame"},
          {"garbage protobuf bytes as the first message (`Ingest`)",
           [&] { return Stream(kIngest, {kGarbage}, car1_token_); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.IngestRequest"},
          {"garbage protobuf bytes after a good `SessionStart` and frame (`Ingest`)",
           [&] { return Stream(kIngest, {start_bytes, frame_bytes, kGarbage}, car1_token_); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.IngestRequest"},
          {"`session_start.map_id` of an unknown map `nosuchmap` (admin token)",
           [&] { return Ingest(kTestAdminToken, "nosuchmap", "car1", one); }, "NOT_FOUND", "nosuchmap"},
          {"`session_start.map_id` empty (admin token)", [&] { return Ingest(kTestAdminToken, "", "car1", one); },
           "INVALID_ARGUMENT", "map_id: required"},
          {"`session_start.robot_id` `car/1` (admin token)",
           [&] { return Ingest(kTestAdminToken, "street", "car/1", one); }, "INVALID_ARGUMENT",
           "session_start.robot_id: character 3"},
          {"`session_start.robot_id` of a robot not registered on the map (admin token)",
           [&] { return Ingest(kTestAdminToken, "street", "ghost", one); }, "NOT_FOUND",
           "session_start.robot_id: robot \"ghost\" is not registered"},
          {"car1's token streaming as car2", [&] { return Ingest(car1_token_, "street", "car2", one); },
           "PERMISSION_DENIED", "may not ingest as robot \"car2\""},
          {"car1's token streaming as car1 into map `yard` (car1 is registered on `street`)",
           [&] { return Ingest(car1_token_, "yard", "car1", one); }, "PERMISSION_DENIED", "authorization"},
          {"a viewer-role robot's token streaming as itself",
           [&] { return Ingest(display_token_, "street", "display1", one); }, "PERMISSION_DENIED",
           "authorization"},
          {"the read-only viewer token streaming", [&] { return Ingest(kTestViewerToken, "street", "car1", one); },
           "PERMISSION_DENIED", "may not ingest"},
          {"a revoked robot's token",
           [&] {
             const std::string token = Register("gone", "street", RobotRole::kMapper);
             EXPECT_TRUE(admin_->RevokeRobot("gone", "street").ok());
             return Ingest(token, "street", "gone", one);
           },
           "UNAUTHENTICATED", "authorization: unknown"},
          {"frame `seq` 0", [&] { return Frame([](v1::ScanFrame& f) { f.set_seq(0); }); }, "rejected (ack)",
           "frame.seq"},
          {"frame `timestamp_s` NaN",
           [&] { return Frame([](v1::ScanFrame& f) { f.set_timestamp_s(std::nan("")); }); }, "rejected (ack)",
           "frame.timestamp_s"},
          {"frame `point_count` 0 and no points",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               f.set_point_count(0);
               f.clear_points();
             });
           },
           "rejected (ack)", "frame.point_count"},
          {"frame of 6000 points, above `limits.max_points_per_frame` = 5000",
           [&] { return Ingest(car1_token_, "street", "car1", {SyntheticFrame(1, 6000)}); }, "rejected (ack)",
           "frame.point_count: 6000 exceeds the limit of 5000"},
          {"frame `points` one byte short of 16 * `point_count`",
           [&] { return Frame([](v1::ScanFrame& f) { f.set_points(f.points().substr(1)); }); }, "rejected (ack)",
           "frame.points: expected 1600 bytes"},
          {"frame with NaN y of point 7",
           [&] { return Frame([](v1::ScanFrame& f) { SetFloat(&f, 16 * 7 + 4, std::nanf("")); }); },
           "rejected (ack)", "frame.points[7]"},
          {"frame with +Inf intensity of point 99",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               SetFloat(&f, 16 * 99 + 12, std::numeric_limits<float>::infinity());
             });
           },
           "rejected (ack)", "frame.points[99]"},
          {"frame `point_encoding` 7 (no such encoding)",
           [&] { return Frame([](v1::ScanFrame& f) { f.set_point_encoding(static_cast<v1::PointEncoding>(7)); }); },
           "rejected (ack)", "frame.point_encoding: unknown value 7"},
          {"frame `points_compression` 5 (no such compression)",
           [&] {
             return Frame([](v1::ScanFrame& f) { f.set_points_compression(static_cast<v1::PointCompression>(5)); });
           },
           "rejected (ack)", "frame.points_compression: unknown value 5"},
          {"frame `point_encoding` INT16 without `point_step_m`",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               Encode(&f, "int16");
               f.clear_point_step_m();
             });
           },
           "rejected (ack)", "frame.point_step_m: required with int16 encodings"},
          {"frame INT16 `point_step_m` 2 (above 1 m)",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               Encode(&f, "int16");
               f.set_point_step_m(2.f);
             });
           },
           "rejected (ack)", "frame.point_step_m: required with int16 encodings: 0.0001 to 1 m, got 2"},
          {"frame INT16_DELTA `intensity_step` NaN",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               Encode(&f, "int16-delta-zstd");
               f.set_intensity_step(std::nanf(""));
             });
           },
           "rejected (ack)", "frame.intensity_step: required with int16 encodings"},
          {"frame FLOAT32 with `point_step_m` 0.004",
           [&] { return Frame([](v1::ScanFrame& f) { f.set_point_step_m(0.004f); }); }, "rejected (ack)",
           "frame.point_step_m: must be unset with POINT_ENCODING_FLOAT32"},
          {"frame INT16 `points` one byte short of 8 * `point_count`",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               Encode(&f, "int16");
               f.set_points(f.points().substr(1));
             });
           },
           "rejected (ack)", "frame.points: expected 800 bytes (8 per point for point_count 100), got 799"},
          {"frame ZSTD `points` that are not a zstd frame",
           [&] {
             return Frame([](v1::ScanFrame& f) { f.set_points_compression(v1::POINT_COMPRESSION_ZSTD); });
           },
           "rejected (ack)", "frame.points: not a zstd frame"},
          {"frame ZSTD `points` stating 792 bytes (99 INT16 records) for 100 points",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               Encode(&f, "int16");
               f.set_points(ZstdOf(f.points().substr(8), true));
               f.set_points_compression(v1::POINT_COMPRESSION_ZSTD);
             });
           },
           "rejected (ack)", "frame.points: zstd frame holds 792 bytes, expected 800"},
          {"frame ZSTD `points`: 16 MiB of zeros without a stated size (a decompression bomb)",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               Encode(&f, "int16");
               f.set_points(ZstdOf(std::string(16 << 20, '\0'), false));
               f.set_points_compression(v1::POINT_COMPRESSION_ZSTD);
             });
           },
           "rejected (ack)", "frame.points: zstd data decompresses to more than 800 bytes"},
          {"frame ZSTD `points` cut 3 bytes short",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               Encode(&f, "int16-delta-zstd");
               f.set_points(f.points().substr(0, f.points().size() - 3));
             });
           },
           "rejected (ack)", "frame.points: zstd data does not decompress"},
          {"frame FLOAT32 ZSTD with NaN x of point 3",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               SetFloat(&f, 16 * 3, std::nanf(""));
               f.set_points(ZstdOf(f.points(), true));
               f.set_points_compression(v1::POINT_COMPRESSION_ZSTD);
             });
           },
           "rejected (ack)", "frame.points[3]: non-finite value"},
          {"frame `rings` of 3 bytes for 100 points",
           [&] { return Frame([](v1::ScanFrame& f) { f.set_rings("abc"); }); }, "rejected (ack)",
           "frame.rings"},
          {"frame `probabilities` of 3 bytes for 100 points",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               f.set_probabilities("abc");
               f.set_probabilities_source("robot-cnn");
             });
           },
           "rejected (ack)", "frame.probabilities: expected 2 bytes per point (200), got 3"},
          {"frame `probabilities` whose point 5 has p_static + p_movable = 256",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               std::string bytes(200, '\0');
               bytes[10] = static_cast<char>(200);
               bytes[11] = static_cast<char>(56);
               f.set_probabilities(bytes);
               f.set_probabilities_source("robot-cnn");
             });
           },
           "rejected (ack)", "frame.probabilities[5]"},
          {"frame `probabilities` without `probabilities_source`",
           [&] { return Frame([](v1::ScanFrame& f) { f.set_probabilities(std::string(200, '\0')); }); },
           "rejected (ack)", "frame.probabilities_source: required with probabilities"},
          {"frame without `t_odom_base`", [&] { return Frame([](v1::ScanFrame& f) { f.clear_t_odom_base(); }); },
           "rejected (ack)", "frame.t_odom_base: required"},
          {"frame `t_base_sensor` with the all-zero quaternion",
           [&] { return Frame([](v1::ScanFrame& f) { f.mutable_t_base_sensor()->mutable_rotation()->set_w(0); }); },
           "rejected (ack)", "frame.t_base_sensor.rotation"},
          {"frame `t_map_sensor` with translation x = NaN",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               f.mutable_t_map_sensor()->mutable_translation_m()->set_x(std::nan(""));
             });
           },
           "rejected (ack)", "frame.t_map_sensor.translation_m"},
          {"frame `gnss.lat_deg` 91",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               f.mutable_gnss()->set_lat_deg(91);
               f.mutable_gnss()->set_horizontal_stddev_m(1);
             });
           },
           "rejected (ack)", "frame.gnss.lat_deg"},
          {"frame `gnss.horizontal_stddev_m` 0",
           [&] {
             return Frame([](v1::ScanFrame& f) {
               f.mutable_gnss()->set_lat_deg(49);
               f.mutable_gnss()->set_lon_deg(8.4);
             });
           },
           "rejected (ack)", "frame.gnss.horizontal_stddev_m"},
          {"seq 2 sent after seqs 1 and 3 are durable (a skipped seq sent late; admin token as car2)",
           [&] {
             return Ingest(kTestAdminToken, "street", "car2",
                           {SyntheticFrame(1, 100), SyntheticFrame(3, 100), SyntheticFrame(2, 100)});
           },
           "rejected (ack)", "seq"},
          // FINDING (minor): gRPC's own text names neither a field nor grpc.max_message_bytes
          // (SessionAccepted.max_message_bytes tells the robot the limit beforehand).
          {"an `IngestRequest` of 1.1 MB, above `grpc.max_message_bytes` = 1 MiB",
           [&] { return Ingest(car1_token_, "street", "car1", {SyntheticFrame(1, 70000)}); },
           "RESOURCE_EXHAUSTED", "larger than max"},
      });
}

TEST_F(BadInputsTest, GrpcMapService) {
  ASSERT_NO_FATAL_FAILURE(Populate());
  const std::string page_token = RegionPageToken();
  ASSERT_FALSE(page_token.empty());
  RunGroup(
      "gRPC MapService",
      {
          {"`GetRegion` without `box_map`", [&] { return Region([](v1::GetRegionRequest& r) { r.clear_box_map(); }); },
           "INVALID_ARGUMENT", "box_map: required"},
          {"`GetRegion` box with `max_m.y` < `min_m.y`",
           [&] { return Region([](v1::GetRegionRequest& r) { r.mutable_box_map()->mutable_max_m()->set_y(-20); }); },
           "INVALID_ARGUMENT", "box_map.max_m.y: must exceed min_m.y"},
          {"`GetRegion` box with `min_m.z` = -Inf",
           [&] {
             return Region([](v1::GetRegionRequest& r) {
               r.mutable_box_map()->mutable_min_m()->set_z(-std::numeric_limits<double>::infinity());
             });
           },
           "INVALID_ARGUMENT", "box_map.min_m.z: must be finite"},
          {"`GetRegion` `lod` = 9", [&] { return Region([](v1::GetRegionRequest& r) { r.set_lod(9); }); },
           "INVALID_ARGUMENT", "lod: at most 8, got 9"},
          {"`GetRegion` `filter.min_reflectance` 1.5",
           [&] { return Region([](v1::GetRegionRequest& r) { r.mutable_filter()->set_min_reflectance(1.5f); }); },
           "INVALID_ARGUMENT", "filter.min_reflectance"},
          {"`GetRegion` `filter.types` = [`DYNAMIC_TYPE_UNSPECIFIED`]",
           [&] {
             return Region([](v1::GetRegionRequest& r) { r.mutable_filter()->add_types(v1::DYNAMIC_TYPE_UNSPECIFIED); });
           },
           "INVALID_ARGUMENT", "filter.types[0]"},
          {"`GetRegion` `page_token` of 5 random bytes",
           [&] { return Region([](v1::GetRegionRequest& r) { r.set_page_token("\x01\x02\x03\x04\x05"); }); },
           "INVALID_ARGUMENT", "page_token: not a region page token"},
          {"`GetRegion` `page_token` of a request with another box",
           [&] { return Region([&](v1::GetRegionRequest& r) { r.set_page_token(page_token); }); },
           "INVALID_ARGUMENT", "page_token: belongs to another request"},
          {"`GetRegion` map id `..`", [&] { return Region([](v1::GetRegionRequest& r) { r.set_map_id(".."); }); },
           "INVALID_ARGUMENT", "map_id: must start with a letter or a digit"},
          {"`GetRegion` map id of 65 characters",
           [&] { return Region([](v1::GetRegionRequest& r) { r.set_map_id(std::string(65, 'm')); }); },
           "INVALID_ARGUMENT", "map_id: at most 64 characters"},
          {"`GetRegion` map id of invalid UTF-8 (raw bytes `a\\xffb`)",
           [&] { return AnswerOf(RawUnary(kGetRegion, kInvalidUtf8MapId, kTestViewerToken)); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.GetRegionRequest"},
          {"`GetRegion` of an unknown map",
           [&] { return Region([](v1::GetRegionRequest& r) { r.set_map_id("nosuchmap"); }); }, "NOT_FOUND",
           "map_id: unknown map \"nosuchmap\""},
          {"garbage protobuf bytes to `GetRegion`",
           [&] { return AnswerOf(RawUnary(kGetRegion, kGarbage, kTestViewerToken)); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.GetRegionRequest"},
          {"`GetRegion` without an `authorization` header",
           [&] { return Region([](v1::GetRegionRequest&) {}, ""); }, "UNAUTHENTICATED",
           "authorization: missing bearer token"},
          {"`GetRegion` with `authorization: Basic dXNlcjpwYXNz`",
           [&] {
             return AnswerOf(RawUnary(kGetRegion, RegionRequest().SerializeAsString(), "",
                                      {{"authorization", "Basic dXNlcjpwYXNz"}}));
           },
           "UNAUTHENTICATED", "authorization"},
          {"token of another map's robot reading a map (car1 of `street` reads `yard`)",
           [&] { return Region([](v1::GetRegionRequest& r) { r.set_map_id("yard"); }, car1_token_); },
           "PERMISSION_DENIED", "yard"},
          {"a robot's old token after `RotateRobotToken`",
           [&] {
             const std::string old_token = Register("rotbot", "street", RobotRole::kMapper);
             EXPECT_TRUE(admin_->RotateRobotToken("rotbot", "street").ok());
             return Region([](v1::GetRegionRequest&) {}, old_token);
           },
           "UNAUTHENTICATED", "authorization: unknown"},
          {"`GetRegion` over +-1e9 m without `max_cells` (not an error: the answer is cut)",
           [&] {
             return Region([](v1::GetRegionRequest& r) {
               SetBox(r.mutable_box_map(), -1e9, -1e9, -1e9, 1e9, 1e9, 1e9);
             });
           },
           "OK", "cells=100 truncated=true"},
          {"`GetCostmap` without `box_map`", [&] { return Costmap([](v1::GetCostmapRequest& r) { r.clear_box_map(); }); },
           "INVALID_ARGUMENT", "box_map: required"},
          {"`GetCostmap` `z_max_m` < `z_min_m`",
           [&] { return Costmap([](v1::GetCostmapRequest& r) { r.set_z_max_m(-3); }); }, "INVALID_ARGUMENT",
           "z_max_m: must be at least z_min_m"},
          {"`GetCostmap` `resolution_m` 0.05 below the voxel size 0.2",
           [&] { return Costmap([](v1::GetCostmapRequest& r) { r.set_resolution_m(0.05); }); }, "INVALID_ARGUMENT",
           "resolution_m"},
          {"`GetCostmap` rows of +-1e9 m at the voxel size",
           [&] {
             return Costmap([](v1::GetCostmapRequest& r) {
               r.mutable_box_map()->mutable_min_m()->set_x(-1e9);
               r.mutable_box_map()->mutable_max_m()->set_x(1e9);
             });
           },
           "INVALID_ARGUMENT", "box_map: a row of"},
          {"`GetCostmap` with a region's `page_token`",
           [&] { return Costmap([&](v1::GetCostmapRequest& r) { r.set_page_token(page_token); }); },
           "INVALID_ARGUMENT", "page_token: not a costmap page token"},
          {"`ExportMap` without `format`",
           [&] { return Stream(kExportMap, {With(v1::ExportMapRequest(), [](v1::ExportMapRequest& r) {
                                              r.set_map_id("street");
                                            }).SerializeAsString()},
                               kTestViewerToken); },
           "INVALID_ARGUMENT", "format: required"},
          {"`StreamChanges` of an unknown map",
           [&] { return Stream(kStreamChanges, {With(v1::StreamChangesRequest(), [](v1::StreamChangesRequest& r) {
                                                  r.set_map_id("nosuchmap");
                                                }).SerializeAsString()},
                               kTestViewerToken); },
           "NOT_FOUND", "map_id: unknown map"},
          {"garbage protobuf bytes to `StreamChanges`",
           [&] { return Stream(kStreamChanges, {kGarbage}, kTestViewerToken); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.StreamChangesRequest"},
      });
}

TEST_F(BadInputsTest, GrpcAdminService) {
  const std::string not_osm = temp_.File("not-osm.xml");
  ASSERT_TRUE(testdata::WriteFile(not_osm, "this is not an OpenStreetMap file\n").ok());
  RunGroup(
      "gRPC AdminService",
      {
          {"`CreateMap` map id `..`", [&] { return CreateMap([](v1::CreateMapRequest& r) { r.set_map_id(".."); }); },
           "INVALID_ARGUMENT", "map_id: must start with a letter or a digit"},
          {"`CreateMap` map id `a/b`", [&] { return CreateMap([](v1::CreateMapRequest& r) { r.set_map_id("a/b"); }); },
           "INVALID_ARGUMENT", "map_id: character 1 is not one of"},
          {"`CreateMap` empty map id", [&] { return CreateMap([](v1::CreateMapRequest& r) { r.clear_map_id(); }); },
           "INVALID_ARGUMENT", "map_id: required"},
          {"`CreateMap` map id of invalid UTF-8 (raw bytes `a\\xffb`)",
           [&] { return AnswerOf(RawUnary(kCreateMap, kInvalidUtf8MapId, kTestAdminToken)); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.CreateMapRequest"},
          {"`CreateMap` `origin.lat_deg` 91",
           [&] { return CreateMap([](v1::CreateMapRequest& r) { r.mutable_origin()->set_lat_deg(91); }); },
           "INVALID_ARGUMENT", "origin.lat_deg"},
          {"`CreateMap` `origin.lon_deg` NaN",
           [&] { return CreateMap([](v1::CreateMapRequest& r) { r.mutable_origin()->set_lon_deg(std::nan("")); }); },
           "INVALID_ARGUMENT", "origin.lon_deg"},
          {"`CreateMap` `origin.alt_m` +Inf",
           [&] {
             return CreateMap([](v1::CreateMapRequest& r) {
               r.mutable_origin()->set_alt_m(std::numeric_limits<double>::infinity());
             });
           },
           "INVALID_ARGUMENT", "origin.alt_m"},
          {"`CreateMap` `voxel_size_m` 0.01",
           [&] { return CreateMap([](v1::CreateMapRequest& r) { r.set_voxel_size_m(0.01); }); }, "INVALID_ARGUMENT",
           "voxel_size_m"},
          {"`CreateMap` `max_range_m` 1001",
           [&] { return CreateMap([](v1::CreateMapRequest& r) { r.set_max_range_m(1001); }); }, "INVALID_ARGUMENT",
           "max_range_m"},
          {"`CreateMap` `osm_path` without an origin",
           [&] {
             return CreateMap([&](v1::CreateMapRequest& r) {
               r.clear_origin();
               r.set_osm_path(testdata::DataPath("osm/OSM_2011_09_30_drive_0028_small.xml"));
             });
           },
           "INVALID_ARGUMENT", "origin: required with osm_path"},
          {"`CreateMap` `osm_path` of a missing file",
           [&] { return CreateMap([&](v1::CreateMapRequest& r) { r.set_osm_path(temp_.File("absent.osm")); }); },
           "NOT_FOUND", "osm_path: cannot read"},
          {"`CreateMap` `osm_path` of a text file that is not OSM XML",
           [&] { return CreateMap([&](v1::CreateMapRequest& r) { r.set_osm_path(not_osm); }); }, "INVALID_ARGUMENT",
           "osm_path: "},
          {"`CreateMap` `ray_tracing` `bundled`",
           [&] { return CreateMap([](v1::CreateMapRequest& r) { r.set_ray_tracing("bundled"); }); },
           "INVALID_ARGUMENT", "ray_tracing"},
          {"`CreateMap` of the existing map `street`",
           [&] { return CreateMap([](v1::CreateMapRequest& r) { r.set_map_id("street"); }); }, "ALREADY_EXISTS",
           "map_id: map \"street\" already exists"},
          {"`CreateMap` with the read-only viewer token",
           [&] { return CreateMap([](v1::CreateMapRequest&) {}, kTestViewerToken); }, "PERMISSION_DENIED",
           "read-only"},
          {"`CreateMap` with a robot's token", [&] { return CreateMap([](v1::CreateMapRequest&) {}, car1_token_); },
           "PERMISSION_DENIED", "robot \"car1\""},
          {"`RegisterRobot` `role` unspecified",
           [&] { return RegisterRobot([](v1::RegisterRobotRequest& r) { r.clear_role(); }); }, "INVALID_ARGUMENT",
           "role: required"},
          {"`RegisterRobot` on an unknown map",
           [&] { return RegisterRobot([](v1::RegisterRobotRequest& r) { r.set_map_id("nosuchmap"); }); },
           "NOT_FOUND", "map_id: unknown map"},
          {"`RegisterRobot` robot id of 65 characters",
           [&] { return RegisterRobot([](v1::RegisterRobotRequest& r) { r.set_robot_id(std::string(65, 'r')); }); },
           "INVALID_ARGUMENT", "robot_id: at most 64 characters"},
          {"garbage protobuf bytes to `RegisterRobot`",
           [&] { return AnswerOf(RawUnary(kRegisterRobot, kGarbage, kTestAdminToken)); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.RegisterRobotRequest"},
          {"`RotateRobotToken` of a robot not registered",
           [&] {
             v1::RotateRobotTokenRequest request;
             request.set_robot_id("ghost");
             request.set_map_id("street");
             return Unary(kRotateRobotToken, request, kTestAdminToken);
           },
           "NOT_FOUND", "robot_id: robot \"ghost\" is not registered"},
          {"`RevokeRobot` robot id `..`",
           [&] {
             v1::RevokeRobotRequest request;
             request.set_robot_id("..");
             request.set_map_id("street");
             return Unary(kRevokeRobot, request, kTestAdminToken);
           },
           "INVALID_ARGUMENT", "robot_id: must start with a letter or a digit"},
          {"`DeleteMap` of an unknown map",
           [&] {
             v1::DeleteMapRequest request;
             request.set_map_id("nosuchmap");
             return Unary(kDeleteMap, request, kTestAdminToken);
           },
           "NOT_FOUND", "map_id: unknown map"},
          {"`DeleteMap` with an empty map id",
           [&] { return Unary(kDeleteMap, v1::DeleteMapRequest(), kTestAdminToken); }, "INVALID_ARGUMENT",
           "map_id: required"},
          {"`ListRobots` of map `yard` with car1's token (of `street`)",
           [&] {
             v1::ListRobotsRequest request;
             request.set_map_id("yard");
             return Unary(kListRobots, request, car1_token_);
           },
           "PERMISSION_DENIED", "yard"},
      });
}

TEST_F(BadInputsTest, GrpcPlanningAndLocalizationService) {
  ASSERT_NO_FATAL_FAILURE(Populate());
  MapSpec osm;
  osm.map_id = "karlsruhe";
  osm.origin = Geodetic{48.984, 8.398, 115.0};
  osm.osm_path = testdata::DataPath("osm/OSM_2011_09_30_drive_0028_small.xml");
  auto created = admin_->CreateMap(osm);
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  ASSERT_TRUE(created->has_road_network);
  RunGroup(
      "gRPC PlanningService / LocalizationService",
      {
          {"`PlanRoute` `mode` unspecified",
           [&] { return PlanRoute([](v1::PlanRouteRequest& r) { r.clear_mode(); }); }, "INVALID_ARGUMENT",
           "mode: required"},
          {"`PlanRoute` without `start`", [&] { return PlanRoute([](v1::PlanRouteRequest& r) { r.clear_start(); }); },
           "INVALID_ARGUMENT", "start: required"},
          {"`PlanRoute` `goal` with no location set",
           [&] { return PlanRoute([](v1::PlanRouteRequest& r) { r.mutable_goal()->Clear(); }); }, "INVALID_ARGUMENT",
           "goal: required (position_map_m or geodetic)"},
          {"`PlanRoute` `start.position_map_m.x` NaN",
           [&] {
             return PlanRoute([](v1::PlanRouteRequest& r) {
               r.mutable_start()->mutable_position_map_m()->set_x(std::nan(""));
             });
           },
           "INVALID_ARGUMENT", "start.position_map_m: must be finite"},
          {"`PlanRoute` `goal.geodetic.lat_deg` 95",
           [&] {
             return PlanRoute([](v1::PlanRouteRequest& r) {
               r.mutable_goal()->mutable_geodetic()->set_lat_deg(95);
             });
           },
           "INVALID_ARGUMENT", "goal.geodetic.lat_deg"},
          {"`PlanRoute` `max_snap_distance_m` -1",
           [&] { return PlanRoute([](v1::PlanRouteRequest& r) { r.set_max_snap_distance_m(-1); }); },
           "INVALID_ARGUMENT", "max_snap_distance_m"},
          {"`PlanRoute` on a map without a road network", [&] { return PlanRoute([](v1::PlanRouteRequest&) {}); },
           "FAILED_PRECONDITION", "has no road network"},
          {"`PlanRoute` geodetic `start` on a map without an origin",
           [&] {
             return PlanRoute([](v1::PlanRouteRequest& r) {
               r.set_map_id("blank");
               r.mutable_start()->mutable_geodetic()->set_lat_deg(49);
               r.mutable_start()->mutable_geodetic()->set_lon_deg(8.4);
             });
           },
           "FAILED_PRECONDITION", "start.geodetic: map \"blank\" has no origin"},
          {"`PlanRoute` `start` 100 km from the nearest road",
           [&] {
             return PlanRoute([](v1::PlanRouteRequest& r) {
               r.set_map_id("karlsruhe");
               r.mutable_start()->mutable_position_map_m()->set_x(1e5);
               r.mutable_goal()->mutable_position_map_m()->set_x(0);
             });
           },
           "OUT_OF_RANGE", "start"},
          {"`PlanRoute` on an unknown map",
           [&] { return PlanRoute([](v1::PlanRouteRequest& r) { r.set_map_id("nosuchmap"); }); }, "NOT_FOUND",
           "map_id: unknown map"},
          {"garbage protobuf bytes to `PlanRoute`",
           [&] { return AnswerOf(RawUnary(kPlanRoute, kGarbage, kTestViewerToken)); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.PlanRouteRequest"},
          {"`GetPose` empty `robot_id`", [&] { return GetPose([](v1::GetPoseRequest& r) { r.clear_robot_id(); }); },
           "INVALID_ARGUMENT", "robot_id: required"},
          {"`GetPose` of a robot with no pose",
           [&] { return GetPose([](v1::GetPoseRequest& r) { r.set_robot_id("car2"); }); }, "NOT_FOUND",
           "robot_id: no pose of robot \"car2\""},
          {"`GetPose` `robot_id` `../x`",
           [&] { return GetPose([](v1::GetPoseRequest& r) { r.set_robot_id("../x"); }); }, "INVALID_ARGUMENT",
           "robot_id: character 2 is not one of [A-Za-z0-9_.-]"},
          {"`GetPose` `timestamp_s` before the kept history",
           [&] { return GetPose([](v1::GetPoseRequest& r) { r.set_timestamp_s(1.0); }); }, "NOT_FOUND",
           "timestamp_s: older than the kept pose history"},
          {"`GetPose` `timestamp_s` NaN",
           [&] { return GetPose([](v1::GetPoseRequest& r) { r.set_timestamp_s(std::nan("")); }); },
           "INVALID_ARGUMENT", "timestamp_s: not a finite number"},
          {"`GetPose` of another map's robot with car1's token",
           [&] { return GetPose([](v1::GetPoseRequest& r) { r.set_robot_id("yardbot"); }, car1_token_); },
           "PERMISSION_DENIED", "of another map"},
          {"`GetPose` without an `authorization` header",
           [&] { return GetPose([](v1::GetPoseRequest&) {}, ""); }, "UNAUTHENTICATED", "authorization"},
          {"`StreamPoses` `robot_ids` = [`car1`, ``]",
           [&] {
             v1::StreamPosesRequest request;
             request.add_robot_ids("car1");
             request.add_robot_ids("");
             return Stream(kStreamPoses, {request.SerializeAsString()}, kTestViewerToken);
           },
           "INVALID_ARGUMENT", "robot_ids[1]: required"},
          {"garbage protobuf bytes to `StreamPoses`",
           [&] { return Stream(kStreamPoses, {kGarbage}, kTestViewerToken); }, "INVALID_ARGUMENT",
           "request: the bytes are not a mapserver.v1.StreamPosesRequest"},
      });
}

TEST_F(BadInputsTest, HttpQueryApi) {
  ASSERT_NO_FATAL_FAILURE(Populate());
  const std::string region = "/api/v1/maps/street/region?";
  const std::string box = "box=-10,-10,-10,10,10,10";
  RunGroup(
      "HTTP query API",
      {
          {"box with 5 numbers: `GET /api/v1/maps/street/region?box=0,0,0,1,1`",
           [&] { return Get(region + "box=0,0,0,1,1"); }, "400 INVALID_ARGUMENT", "box: expected 6"},
          {"box number `1e400`: `GET .../region?box=0,0,0,1,1e400,1`",
           [&] { return Get(region + "box=0,0,0,1,1e400,1"); }, "400 INVALID_ARGUMENT", "box[4]: not a finite"},
          {"no box: `GET .../region`", [&] { return Get("/api/v1/maps/street/region"); }, "400 INVALID_ARGUMENT",
           "box: required"},
          {"box inverted on x: `GET .../region?box=5,0,0,-5,1,1`", [&] { return Get(region + "box=5,0,0,-5,1,1"); },
           "400 INVALID_ARGUMENT", "box_map.max_m.x"},
          {"`lod=9`: `GET .../region?box=...&lod=9`", [&] { return Get(region + box + "&lod=9"); },
           "400 INVALID_ARGUMENT", "lod: expected an integer in [0, 8]"},
          {"`max_cells=4294967296`", [&] { return Get(region + box + "&max_cells=4294967296"); },
           "400 INVALID_ARGUMENT", "max_cells"},
          {"`min_reflectance=1.5`", [&] { return Get(region + box + "&min_reflectance=1.5"); },
           "400 INVALID_ARGUMENT", "min_reflectance"},
          {"`types=static,flying`", [&] { return Get(region + box + "&types=static,flying"); },
           "400 INVALID_ARGUMENT", "types[1]"},
          {"unknown parameter `colour=red`", [&] { return Get(region + box + "&colour=red"); },
           "400 INVALID_ARGUMENT", "colour: unknown parameter"},
          {"`box` given twice", [&] { return Get(region + box + "&" + box); }, "400 INVALID_ARGUMENT",
           "box: given more than once"},
          {"`page_token=xyz1` (not hex)", [&] { return Get(region + box + "&page_token=xyz1"); },
           "400 INVALID_ARGUMENT", "page_token: expected lowercase hex"},
          {"`page_token=00ff` (hex, not a token)", [&] { return Get(region + box + "&page_token=00ff"); },
           "400 INVALID_ARGUMENT", "page_token: not a region page token"},
          {"`format=xml`", [&] { return Get(region + box + "&format=xml"); }, "400 INVALID_ARGUMENT", "format"},
          {"malformed percent escape `box=%zz`", [&] { return Get(region + "box=%zz"); }, "400 INVALID_ARGUMENT",
           "query: malformed percent escape"},
          {"map id `..` in the path: `GET /api/v1/maps/../region`",
           [&] { return Get("/api/v1/maps/../region?" + box); }, "400 INVALID_ARGUMENT",
           "map_id: must start with a letter or a digit"},
          {"map id `%FF` (invalid UTF-8) in the path", [&] { return Get("/api/v1/maps/%FF/region?" + box); },
           "400 INVALID_ARGUMENT", "map_id: character 0 is not one of"},
          {"region of an unknown map", [&] { return Get("/api/v1/maps/nosuchmap/region?" + box); },
           "404 NOT_FOUND", "map_id: unknown map"},
          {"region over +-1e9 m without `max_cells` (not an error: the answer is cut)",
           [&] { return Get(region + "box=-1e9,-1e9,-1e9,1e9,1e9,1e9"); }, "200", "count=100 truncated=true"},
          {"costmap without `z`: `GET .../costmap?box=-5,-5,5,5`",
           [&] { return Get("/api/v1/maps/street/costmap?box=-5,-5,5,5"); }, "400 INVALID_ARGUMENT",
           "z: required"},
          {"costmap `resolution=-1`",
           [&] { return Get("/api/v1/maps/street/costmap?box=-5,-5,5,5&z=-1,1&resolution=-1"); },
           "400 INVALID_ARGUMENT", "resolution"},
          {"changes `since_version=abc`", [&] { return Get("/api/v1/maps/street/changes?since_version=abc"); },
           "400 INVALID_ARGUMENT", "since_version"},
          {"changes `cells=yes`", [&] { return Get("/api/v1/maps/street/changes?cells=yes"); },
           "400 INVALID_ARGUMENT", "cells: expected true or false"},
          {"changes header `Last-Event-ID: -1`",
           [&] { return Get("/api/v1/maps/street/changes", kTestViewerToken, "Last-Event-ID: -1\r\n"); },
           "400 INVALID_ARGUMENT", "Last-Event-ID"},
          {"robot id `..` in `GET /api/v1/robots/../pose`", [&] { return Get("/api/v1/robots/../pose"); },
           "400 INVALID_ARGUMENT", "robot_id: must start with a letter or a digit"},
          {"pose `timestamp_s=nan`", [&] { return Get("/api/v1/robots/car1/pose?timestamp_s=nan"); },
           "400 INVALID_ARGUMENT", "timestamp_s: not a finite number"},
          {"trajectory `max_poses=100001`", [&] { return Get("/api/v1/robots/car1/trajectory?max_poses=100001"); },
           "400 INVALID_ARGUMENT", "max_poses"},
          {"route `mode=boat`", [&] { return Get("/api/v1/maps/street/route?start=0,0&goal=1,1&mode=boat"); },
           "400 INVALID_ARGUMENT", "mode: must be vehicle or foot"},
          {"route `start=1` (one number)", [&] { return Get("/api/v1/maps/street/route?start=1&goal=1,1"); },
           "400 INVALID_ARGUMENT", "start: expected 2"},
          {"route without `goal`", [&] { return Get("/api/v1/maps/street/route?start=0,0"); },
           "400 INVALID_ARGUMENT", "goal: required"},
          {"route `max_snap_distance_m=-3`",
           [&] { return Get("/api/v1/maps/street/route?start=0,0&goal=1,1&max_snap_distance_m=-3"); },
           "400 INVALID_ARGUMENT", "max_snap_distance_m"},
          {"route on a map without a road network",
           [&] { return Get("/api/v1/maps/street/route?start=0,0&goal=1,1"); }, "400 FAILED_PRECONDITION",
           "has no road network"},
          {"roads `frame=utm`", [&] { return Get("/api/v1/maps/street/roads.geojson?frame=utm"); },
           "400 INVALID_ARGUMENT", "frame: must be wgs84 or map"},
          {"roads of a map without a road network", [&] { return Get("/api/v1/maps/street/roads.geojson"); },
           "404 NOT_FOUND", "has no road network"},
          {"robots of an unknown map", [&] { return Get("/api/v1/maps/nosuchmap/robots"); }, "404 NOT_FOUND",
           "map_id: unknown map"},
          {"unknown endpoint `GET /api/v1/nothing`", [&] { return Get("/api/v1/nothing"); }, "404 NOT_FOUND",
           "path: no such endpoint"},
          {"`access_token` given twice",
           [&] {
             return Get(std::string("/api/v1/maps?access_token=") + kTestViewerToken + "&access_token=" +
                            kTestViewerToken,
                        "");
           },
           "400 INVALID_ARGUMENT", "access_token: given more than once"},
          {"no token", [&] { return Get("/api/v1/maps", ""); }, "401 UNAUTHENTICATED", "authorization"},
          {"token of another map's robot reading a map (car1 of `street` reads `yard`)",
           [&] { return Get("/api/v1/maps/yard/region?" + box, car1_token_); }, "403 PERMISSION_DENIED", "yard"},
          {"a request header of 20 KB (`http.max_header_bytes` 16 KiB)",
           [&] { return Get("/api/v1/maps", kTestViewerToken, "X-Pad: " + std::string(20000, 'a') + "\r\n"); },
           "431 INVALID_ARGUMENT", "header: larger than"},
      });
}

TEST_F(BadInputsTest, HttpAdminApi) {
  const std::string good = R"({"map_id": "web", "origin": {"lat_deg": 49.0, "lon_deg": 8.4}})";
  const std::string not_osm = temp_.File("not-osm.xml");
  ASSERT_TRUE(testdata::WriteFile(not_osm, "this is not an OpenStreetMap file\n").ok());
  RunGroup(
      "HTTP admin API",
      {
          {"`POST /api/v1/maps` body not JSON (`{\"map_id\": \"web\",`)",
           [&] { return PostMap(good.substr(0, 17)); }, "400 INVALID_ARGUMENT", "body: invalid JSON"},
          {"`POST /api/v1/maps` with an empty body", [&] { return PostMap(""); }, "400 INVALID_ARGUMENT",
           "body: invalid JSON"},
          {"body a JSON array", [&] { return PostMap("[1, 2]"); }, "400 INVALID_ARGUMENT",
           "body: expected a JSON object"},
          {"invalid UTF-8 map id in `POST /api/v1/maps` body",
           [&] { return PostMap(std::string("{\"map_id\": \"a\xff" "b\"}")); }, "400 INVALID_ARGUMENT",
           "body: invalid JSON"},
          {"map id `\\u00e9t\\u00e9` (valid UTF-8, not ASCII)",
           [&] { return PostMap(R"({"map_id": "\u00e9t\u00e9"})"); }, "400 INVALID_ARGUMENT",
           "map_id: character 0 is not one of"},
          {"no `map_id`", [&] { return PostMap(R"({"origin": {"lat_deg": 49.0, "lon_deg": 8.4}})"); },
           "400 INVALID_ARGUMENT", "map_id: required string"},
          {"`map_id` a number", [&] { return PostMap(R"({"map_id": 5})"); }, "400 INVALID_ARGUMENT",
           "map_id: required string"},
          {"map id `..`", [&] { return PostMap(R"({"map_id": ".."})"); }, "400 INVALID_ARGUMENT",
           "map_id: must start with a letter or a digit"},
          {"unknown field `colour`", [&] { return PostMap(R"({"map_id": "web", "colour": "red"})"); },
           "400 INVALID_ARGUMENT", "colour: unknown field"},
          {"`origin.lat_deg` `\"north\"`",
           [&] { return PostMap(R"({"map_id": "web", "origin": {"lat_deg": "north", "lon_deg": 8.4}})"); },
           "400 INVALID_ARGUMENT", "origin.lat_deg: expected a number"},
          {"`origin` without `lon_deg`", [&] { return PostMap(R"({"map_id": "web", "origin": {"lat_deg": 49}})"); },
           "400 INVALID_ARGUMENT", "origin.lon_deg: required number"},
          {"unknown field `origin.height`",
           [&] { return PostMap(R"({"map_id": "web", "origin": {"lat_deg": 49, "lon_deg": 8, "height": 3}})"); },
           "400 INVALID_ARGUMENT", "origin.height: unknown field"},
          {"`origin.lon_deg` 200",
           [&] { return PostMap(R"({"map_id": "web", "origin": {"lat_deg": 49, "lon_deg": 200}})"); },
           "400 INVALID_ARGUMENT", "origin.lon_deg: must lie in [-180, 180]"},
          {"`origin` a string", [&] { return PostMap(R"({"map_id": "web", "origin": "Karlsruhe"})"); },
           "400 INVALID_ARGUMENT", "origin: expected an object"},
          {"`voxel_size_m` 5", [&] { return PostMap(R"({"map_id": "web", "voxel_size_m": 5})"); },
           "400 INVALID_ARGUMENT", "voxel_size_m"},
          {"`ray_tracing` 7 (a number)", [&] { return PostMap(R"({"map_id": "web", "ray_tracing": 7})"); },
           "400 INVALID_ARGUMENT", "ray_tracing: expected a string"},
          {"`osm_path` of a missing file",
           [&] { return PostMap(R"({"map_id": "web", "origin": {"lat_deg": 49, "lon_deg": 8}, "osm_path": "/nonexistent/x.osm"})"); },
           "404 NOT_FOUND", "osm_path: cannot read"},
          {"`osm_path` of a text file that is not OSM XML",
           [&] {
             return PostMap(R"({"map_id": "web", "origin": {"lat_deg": 49, "lon_deg": 8}, "osm_path": ")" + not_osm +
                            R"("})");
           },
           "400 INVALID_ARGUMENT", "osm_path: "},
          {"`map_id` given twice in the body (`\"dup-a\"`, then `\"dup-b\"`)",
           [&] { return PostMap(R"({"map_id": "dup-a", "map_id": "dup-b"})"); }, "400 INVALID_ARGUMENT",
           "body: map_id: duplicate key"},
          {"`map_id` of the existing map `street`", [&] { return PostMap(R"({"map_id": "street"})"); },
           "409 ALREADY_EXISTS", "already exists"},
          {"unknown query parameter `?dry_run=1`", [&] { return PostMap(good, kTestAdminToken, "/api/v1/maps?dry_run=1"); },
           "400 INVALID_ARGUMENT", "dry_run: unknown parameter"},
          {"`Content-Length: 2097152` announced, above `http.max_body_bytes` 1 MiB",
           [&] {
             return HttpAnswerOf(HttpText(std::string("POST /api/v1/maps HTTP/1.1\r\nHost: x\r\nConnection: close\r\n"
                                                      "Authorization: Bearer ") +
                                          kTestAdminToken +
                                          "\r\nContent-Type: application/json\r\nContent-Length: 2097152\r\n\r\n{}"));
           },
           "413 RESOURCE_EXHAUSTED", "http.max_body_bytes"},
          {"`POST /api/v1/maps` with the read-only viewer token", [&] { return PostMap(good, kTestViewerToken); },
           "403 PERMISSION_DENIED", "authorization"},
          {"`POST /api/v1/maps` with a robot's token", [&] { return PostMap(good, car1_token_); },
           "403 PERMISSION_DENIED", "robot \"car1\""},
          {"rotate the token of a robot not registered: `POST /api/v1/maps/street/robots/ghost/token`",
           [&] { return PostMap("", kTestAdminToken, "/api/v1/maps/street/robots/ghost/token"); }, "404 NOT_FOUND",
           "robot_id: robot \"ghost\" is not registered"},
          {"rotate with robot id `..`: `POST /api/v1/maps/street/robots/../token`",
           [&] { return PostMap("", kTestAdminToken, "/api/v1/maps/street/robots/../token"); },
           "400 INVALID_ARGUMENT", "robot_id: must start with a letter or a digit"},
          {"revoke on an unknown map: `DELETE /api/v1/maps/nosuchmap/robots/car1`",
           [&] { return HttpAnswerOf(Http("DELETE", "/api/v1/maps/nosuchmap/robots/car1", kTestAdminToken)); },
           "404 NOT_FOUND", "map_id: unknown map"},
          {"revoke with the read-only viewer token: `DELETE /api/v1/maps/street/robots/car1`",
           [&] { return HttpAnswerOf(Http("DELETE", "/api/v1/maps/street/robots/car1", kTestViewerToken)); },
           "403 PERMISSION_DENIED", "read-only"},
          {"`PUT /api/v1/maps` (no such method)",
           [&] { return HttpAnswerOf(Http("PUT", "/api/v1/maps", kTestAdminToken, good)); }, "404 NOT_FOUND",
           "path: no such endpoint: PUT /api/v1/maps"},
      });
}

TEST_F(BadInputsTest, ConfigFile) {
  const std::string cert = temp_.File("cert.pem"), key = temp_.File("key.pem");
  const std::string other_cert = temp_.File("other-cert.pem"), other_key = temp_.File("other-key.pem");
  ASSERT_TRUE(MakeCertificate(cert, key) && MakeCertificate(other_cert, other_key))
      << "openssl could not make test certificates";
  const std::string data = temp_.File("config-data");
  RunGroup(
      "Config file",
      {
          {"unknown key `grpc.prot`", [&] { return RunServerWithEdit([](json& c) { c["grpc"]["prot"] = 1; }); },
           "exit code 2", "grpc.prot: unknown key"},
          {"unknown key `auth.viewer_token` (singular)",
           [&] { return RunServerWithEdit([](json& c) { c["auth"]["viewer_token"] = "x"; }); }, "exit code 2",
           "auth.viewer_token: unknown key"},
          {"value out of range `http.threads: 0`",
           [&] { return RunServerWithEdit([](json& c) { c["http"]["threads"] = 0; }); }, "exit code 2",
           "http.threads"},
          {"value out of range `limits.max_frames_per_s: 0`",
           [&] { return RunServerWithEdit([](json& c) { c["limits"]["max_frames_per_s"] = 0; }); }, "exit code 2",
           "limits.max_frames_per_s"},
          {"value out of range `http.max_body_bytes: 100`",
           [&] { return RunServerWithEdit([](json& c) { c["http"]["max_body_bytes"] = 100; }); }, "exit code 2",
           "http.max_body_bytes"},
          {"wrong type `storage.flush_interval_s: \"5\"`",
           [&] { return RunServerWithEdit([](json& c) { c["storage"]["flush_interval_s"] = "5"; }); },
           "exit code 2", "storage.flush_interval_s: expected number"},
          {"wrong type `auth.enabled: \"yes\"`",
           [&] { return RunServerWithEdit([](json& c) { c["auth"]["enabled"] = "yes"; }); }, "exit code 2",
           "auth.enabled"},
          {"choice `storage.on_lost_frames: \"ignore\"`",
           [&] { return RunServerWithEdit([](json& c) { c["storage"]["on_lost_frames"] = "ignore"; }); },
           "exit code 2", "storage.on_lost_frames"},
          {"choice `dynamics.estimator: \"magic\"`",
           [&] { return RunServerWithEdit([](json& c) { c["dynamics"]["estimator"] = "magic"; }); }, "exit code 2",
           "dynamics.estimator"},
          {"`data_dir: \"\"`", [&] { return RunServerWithEdit([](json& c) { c["data_dir"] = ""; }); }, "exit code 2",
           "data_dir: expected non-empty string"},
          {"duplicate key `log.level`",
           [&] {
             return RunServerWithConfig(R"({"data_dir": ")" + data + R"(", "log": {"level": "info", "level": "debug"}})");
           },
           "exit code 2", "log.level: duplicate key"},
          {"invalid JSON (a trailing comma)",
           [&] { return RunServerWithConfig(R"({"data_dir": ")" + data + R"(", "grpc": {"port": 0,}})"); },
           "exit code 2", "invalid JSON"},
          {"a JSON array at the top level", [&] { return RunServerWithConfig("[1, 2]"); }, "exit code 2",
           "(top level): expected object"},
          {"`grpc.port` = `http.port` = 9000",
           [&] {
             return RunServerWithEdit([](json& c) {
               c["grpc"]["port"] = 9000;
               c["http"]["port"] = 9000;
             });
           },
           "exit code 2", "http.port: must differ from grpc.port"},
          {"`grpc.max_message_bytes` 65536, too small for `limits.max_points_per_frame` 5000",
           [&] { return RunServerWithEdit([](json& c) { c["grpc"]["max_message_bytes"] = 65536; }); },
           "exit code 2", "grpc.max_message_bytes"},
          {"`auth.admin_token` of 5 characters",
           [&] { return RunServerWithEdit([](json& c) { c["auth"]["admin_token"] = "short"; }); }, "exit code 2",
           "auth.admin_token"},
          {"`tls.cert_file` without `tls.key_file`",
           [&] { return RunServerWithEdit([&](json& c) { c["tls"]["cert_file"] = cert; }); }, "exit code 2",
           "tls.key_file"},
          {"TLS key not matching certificate",
           [&] {
             return RunServerWithEdit([&](json& c) {
               c["tls"]["cert_file"] = cert;
               c["tls"]["key_file"] = other_key;
             });
           },
           "exit code 1", "tls.key_file"},
          {"`tls.cert_file` a text file, not PEM",
           [&] {
             return RunServerWithEdit([&](json& c) {
               c["tls"]["cert_file"] = temp_.path() + "/mapserver.json";
               c["tls"]["key_file"] = key;
             });
           },
           "exit code 1", "tls.cert_file"},
          {"`tls.key_file` a missing file",
           [&] {
             return RunServerWithEdit([&](json& c) {
               c["tls"]["cert_file"] = cert;
               c["tls"]["key_file"] = temp_.File("absent-key.pem");
             });
           },
           "exit code 1", "tls.key_file"},
          {"`grpc.listen_address` 192.0.2.1 (not an address of this host)",
           [&] { return RunServerWithEdit([](json& c) { c["grpc"]["listen_address"] = "192.0.2.1"; }); },
           "exit code 1", "grpc: cannot listen on 192.0.2.1"},
          {"`dynamics.model_dir` a missing folder with the `cnn` estimator",
           [&] {
             return RunServerWithEdit([&](json& c) {
               c["dynamics"]["estimator"] = "cnn";
               c["dynamics"]["model_dir"] = temp_.File("no-models");
             });
           },
           "exit code 2", "dynamics"},
          {"`--config` of a missing file", [&] { return RunServer({"--config", temp_.File("absent.json")}); },
           "exit code 2", "absent.json: cannot open"},
          {"`--grpc-port 70000` on the command line",
           [&] { return RunServerWithConfig(BaseConfig(data).dump(), {"--grpc-port", "70000"}); }, "exit code 2",
           "command line: grpc.port"},
          {"`--log-level verbose` on the command line",
           [&] { return RunServerWithConfig(BaseConfig(data).dump(), {"--log-level", "verbose"}); }, "exit code 2",
           "command line: log.level"},
      });
}

TEST_F(BadInputsTest, DataDirectory) {
  // A data folder with a map, a registered robot and its acknowledged frame, cleanly stopped;
  // each case damages a copy of it.
  const std::string prepared = temp_.File("prepared");
  {
    ASSERT_TRUE(fs::create_directories(temp_.File("prepare-work")));
    auto server = ServerProcess::Start(temp_.File("prepare-work"), BaseConfig(prepared).dump(2));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    auto client = MapClient::Connect((*server)->grpc_target(), WithToken(kTestAdminToken));
    ASSERT_TRUE(client.ok());
    MapSpec spec;
    spec.map_id = "site";
    spec.origin = Geodetic{49.0, 8.4, 110.0};
    ASSERT_TRUE(client->CreateMap(spec).ok());
    auto token = client->RegisterRobot("bot", "site", RobotRole::kMapper);
    ASSERT_TRUE(token.ok());
    const Answer acked = Ingest(*token, "site", "bot", {SyntheticFrame(1)},
                                grpc::CreateChannel((*server)->grpc_target(), grpc::InsecureChannelCredentials()));
    ASSERT_EQ(acked.status, "durable (ack)") << acked.message;
    auto stopped = (*server)->Stop();
    ASSERT_TRUE(stopped.ok() && stopped->ExitedWith(0));
  }
  // The robots are in the database; no robots.json is written.
  ASSERT_TRUE(fs::exists(prepared + "/db") && fs::exists(prepared + "/acked.ledger"));
  ASSERT_FALSE(fs::exists(prepared + "/robots.json"));
  // A data folder as earlier versions left it: the database with the map, and the robot in
  // robots.json (imported at the next start; each robots.json case damages the file first).
  const std::string earlier = temp_.File("prepared-earlier");
  {
    ASSERT_TRUE(fs::create_directories(temp_.File("prepare-earlier-work")));
    auto server = ServerProcess::Start(temp_.File("prepare-earlier-work"), BaseConfig(earlier).dump(2));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    auto client = MapClient::Connect((*server)->grpc_target(), WithToken(kTestAdminToken));
    ASSERT_TRUE(client.ok());
    MapSpec spec;
    spec.map_id = "site";
    ASSERT_TRUE(client->CreateMap(spec).ok());
    auto stopped = (*server)->Stop();
    ASSERT_TRUE(stopped.ok() && stopped->ExitedWith(0));
  }
  const json earlier_robots = {
      {"robots",
       {{{"robot_id", "bot"}, {"map_id", "site"}, {"role", "mapper"}, {"salt", "00112233445566778899aabbccddeeff"},
         {"token_sha256", std::string(64, 'a')}, {"registered_timestamp_s", 1.0}}}}};
  ASSERT_TRUE(testdata::WriteFile(earlier + "/robots.json", earlier_robots.dump(1)).ok());
  int copies = 0;
  // A copy of `source` damaged by `damage`, then the server started on it.
  const auto start_on_damaged_copy = [&](const std::string& source,
                                         const std::function<void(const std::string& dir)>& damage) {
    const std::string dir = temp_.File("damaged-" + std::to_string(++copies));
    fs::copy(source, dir, fs::copy_options::recursive);
    damage(dir);
    return RunServerWithConfig(BaseConfig(dir).dump(2));
  };
  const auto start_on_damaged = [&](const std::function<void(const std::string& dir)>& damage) {
    return start_on_damaged_copy(prepared, damage);
  };
  const auto start_on_damaged_earlier = [&](const std::function<void(const std::string& dir)>& damage) {
    return start_on_damaged_copy(earlier, damage);
  };
  const auto edit_robots = [](const std::string& dir, const std::function<void(json&)>& edit) {
    auto text = testdata::ReadFile(dir + "/robots.json");
    ASSERT_TRUE(text.ok()) << text.status().ToString();
    json robots = json::parse(*text);
    edit(robots);
    ASSERT_TRUE(testdata::WriteFile(dir + "/robots.json", robots.dump()).ok());
  };
  RunGroup(
      "Data directory",
      {
          {"`db/` deleted with `acked.ledger` kept",
           [&] { return start_on_damaged([](const std::string& dir) { fs::remove_all(dir + "/db"); }); },
           "exit code 1", "acked.ledger shows that it existed"},
          {"every file in `db/` deleted, the folder and `acked.ledger` kept",
           [&] {
             return start_on_damaged([](const std::string& dir) {
               for (const auto& entry : fs::directory_iterator(dir + "/db")) fs::remove_all(entry.path());
             });
           },
           "exit code 1", "is missing or empty but acked.ledger shows that it existed"},
          {"`db/` deleted in a folder of an earlier version, `robots.json` kept",
           [&] { return start_on_damaged_earlier([](const std::string& dir) { fs::remove_all(dir + "/db"); }); },
           "exit code 1", "is missing or empty but robots.json registers robots"},
          {"`db/CURRENT` overwritten with garbage",
           [&] {
             return start_on_damaged([](const std::string& dir) {
               ASSERT_TRUE(testdata::WriteFile(dir + "/db/CURRENT", "garbage\n").ok());
             });
           },
           "exit code 1", "db"},
          {"`db/` a regular file",
           [&] {
             return start_on_damaged([](const std::string& dir) {
               fs::remove_all(dir + "/db");
               ASSERT_TRUE(testdata::WriteFile(dir + "/db", "not a folder").ok());
             });
           },
           "exit code 1", "db"},
          {"`robots.json` of an earlier version cut in half",
           [&] {
             return start_on_damaged_earlier([](const std::string& dir) {
               auto text = testdata::ReadFile(dir + "/robots.json");
               ASSERT_TRUE(text.ok());
               ASSERT_TRUE(testdata::WriteFile(dir + "/robots.json", text->substr(0, text->size() / 2)).ok());
             });
           },
           "exit code 1", "robots.json: corrupt"},
          {"`robots.json` of an earlier version with role `pilot`",
           [&] {
             return start_on_damaged_earlier([&](const std::string& dir) {
               edit_robots(dir, [](json& r) { r["robots"][0]["role"] = "pilot"; });
             });
           },
           "exit code 1", "robots.json: unknown role of robot \"bot\""},
          {"`robots.json` of an earlier version with a malformed token hash",
           [&] {
             return start_on_damaged_earlier([&](const std::string& dir) {
               edit_robots(dir, [](json& r) { r["robots"][0]["token_sha256"] = "xyz"; });
             });
           },
           "exit code 1", "robots.json: malformed salt or token hash"},
          {"`robots.json` of an earlier version without `robot_id` in an entry",
           [&] {
             return start_on_damaged_earlier([&](const std::string& dir) {
               edit_robots(dir, [](json& r) { r["robots"][0].erase("robot_id"); });
             });
           },
           "exit code 1", "robots.json: corrupt"},
          {"`viewer.token` of 3 characters",
           [&] {
             return start_on_damaged([](const std::string& dir) {
               ASSERT_TRUE(testdata::WriteFile(dir + "/viewer.token", "abc\n").ok());
             });
           },
           "exit code 1", "viewer.token: expected a token of at least 16 characters"},
          {"`viewer.token` a folder",
           [&] {
             return start_on_damaged([](const std::string& dir) {
               fs::remove(dir + "/viewer.token");
               fs::create_directory(dir + "/viewer.token");
             });
           },
           "exit code 1", "viewer.token: not a regular file"},
          {"`acked.ledger` a folder",
           [&] {
             return start_on_damaged([](const std::string& dir) {
               fs::remove(dir + "/acked.ledger");
               fs::create_directory(dir + "/acked.ledger");
             });
           },
           "exit code 1", "acked.ledger"},
          {"the data dir a regular file",
           [&] {
             const std::string file = temp_.File("data-file");
             EXPECT_TRUE(testdata::WriteFile(file, "not a folder").ok());
             return RunServerWithConfig(BaseConfig(file).dump(2));
           },
           "exit code 1", "data_dir"},
      });
}

TEST_F(BadInputsTest, Mapctl) {
  RunGroup(
      "mapctl",
      {
          {"`mapctl region --box` with 5 numbers",
           [&] { return Mapctl({"region", "--map", "street", "--box", "0,0,0,1,1"}); }, "exit code 2",
           "--box: expected 6 comma-separated numbers"},
          {"`mapctl region --box` with min > max",
           [&] { return Mapctl({"region", "--map", "street", "--box", "5,0,0,-5,1,1"}); }, "exit code 2",
           "min must not exceed max"},
          {"`mapctl region --box 0,0,0,0,1,1` (zero width: passes mapctl, refused by the server)",
           [&] { return Mapctl({"region", "--map", "street", "--box", "0,0,0,0,1,1"}); }, "exit code 1",
           "box_map.max_m.x"},
          {"`mapctl region --lod 9`",
           [&] { return Mapctl({"region", "--map", "street", "--box", "0,0,0,1,1,1", "--lod", "9"}); },
           "exit code 2", "--lod"},
          {"`mapctl region --map ..`", [&] { return Mapctl({"region", "--map", "..", "--box", "0,0,0,1,1,1"}); },
           "exit code 1", "map_id: must start with a letter or a digit"},
          {"`mapctl region` of an unknown map",
           [&] { return Mapctl({"region", "--map", "nosuchmap", "--box", "0,0,0,1,1,1"}); }, "exit code 1",
           "NOT_FOUND"},
          {"`mapctl maps create` with `--origin 91,8.4,0`",
           [&] { return Mapctl({"maps", "create", "polar", "--origin", "91,8.4,0"}); }, "exit code 1",
           "origin.lat_deg"},
          {"`mapctl maps create` with `--voxel-size-m 0.01`",
           [&] { return Mapctl({"maps", "create", "fine", "--voxel-size-m", "0.01"}); }, "exit code 1",
           "voxel_size_m"},
          {"`mapctl maps create` with the read-only viewer token",
           [&] { return Mapctl({"maps", "create", "viewers"}, kTestViewerToken); }, "exit code 1",
           "PERMISSION_DENIED"},
          {"`mapctl robots register` with `--role boss`",
           [&] { return Mapctl({"robots", "register", "car9", "--map", "street", "--role", "boss"}); },
           "exit code 2", "--role"},
          {"`mapctl export --format xyz`",
           [&] { return Mapctl({"export", "--map", "street", "--format", "xyz", "--out", temp_.File("x")}); },
           "exit code 2", "--format"},
          {"`mapctl costmap --out map.bmp`",
           [&] { return Mapctl({"costmap", "--map", "street", "--box", "0,0,1,1", "--out", temp_.File("map.bmp")}); },
           "exit code 2", "--out"},
          {"`mapctl --token-file` of a missing file",
           [&] { return Mapctl({"maps", "list", "--token-file", temp_.File("absent.token")}, ""); }, "exit code 1",
           "--token-file: cannot read"},
          {"`mapctl --timeout-s -1`", [&] { return Mapctl({"--timeout-s", "-1", "maps", "list"}); }, "exit code 2",
           "--timeout-s"},
          {"`mapctl replay` of a missing folder",
           [&] { return Mapctl({"replay", temp_.File("no-such-folder"), "--robot", "car1", "--map", "street"}); },
           "exit code 2", "source"},
          {"`mapctl replay` of an empty folder",
           [&] {
             EXPECT_TRUE(fs::create_directories(temp_.File("empty-sequence")));
             return Mapctl({"replay", temp_.File("empty-sequence"), "--robot", "car1", "--map", "street"},
                           car1_token_);
           },
           "exit code 2", "not a replay source"},
      });
}

}  // namespace
}  // namespace mapserver::integration

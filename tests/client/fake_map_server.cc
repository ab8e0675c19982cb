#include "tests/client/fake_map_server.h"

#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server_builder.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <optional>
#include <deque>
#include <thread>

namespace mapserver::clienttest {

struct FakeMapServer::State {
  FakeServerOptions options;
  mutable std::mutex mutex;
  // Guarded by mutex:
  std::vector<v1::ScanFrame> stored;
  std::map<std::string, uint64_t> last_durable;  // by robot
  std::map<uint64_t, int> received;
  std::map<std::string, v1::PoseEstimate> poses;  // by robot
  uint64_t duplicates = 0;
  uint64_t max_in_flight = 0;
  bool dropped = false;
  std::chrono::steady_clock::time_point dropped_at;
  std::vector<std::chrono::steady_clock::time_point> ingest_calls;
  int refused = 0;
  std::vector<FakeSessionStart> starts;
  v1::GetRegionResponse region;
  v1::GetCostmapResponse costmap;
  std::vector<v1::BlockChange> changes;
  std::string export_bytes;
  uint64_t export_version = 0;
  v1::GetRegionRequest region_request;
  v1::GetCostmapRequest costmap_request;
  std::string authorization;
  std::map<std::string, v1::MapInfo> maps;
  std::map<std::string, v1::RobotInfo> robots;

  // Records the token and checks it. Not locked by the caller.
  grpc::Status CheckToken(grpc::ServerContext* context) {
    const auto& metadata = context->client_metadata();
    const auto it = metadata.find("authorization");
    std::string value = it == metadata.end() ? "" : std::string(it->second.data(), it->second.size());
    std::lock_guard lock(mutex);
    authorization = value;
    if (!options.required_token.empty() && value != "Bearer " + options.required_token) {
      return {grpc::StatusCode::UNAUTHENTICATED, "fake: bad token"};
    }
    return grpc::Status::OK;
  }
};

namespace {

using IngestStream = grpc::ServerReaderWriter<v1::IngestResponse, v1::IngestRequest>;

// Writes the acks (and poses) of one session from its own thread, so that the handler keeps
// reading while acks are slow: the fake then sees how many frames the client has in flight.
class Acker {
 public:
  Acker(IngestStream* stream, int delay_ms) : stream_(stream), delay_ms_(delay_ms) {
    thread_ = std::thread([this] { Loop(); });
  }
  ~Acker() { Stop(); }

  void Push(v1::IngestResponse response) {
    std::lock_guard lock(mutex_);
    queue_.push_back(std::move(response));
    changed_.notify_all();
  }
  // Writes what is queued, then ends the thread.
  void Stop() {
    {
      std::lock_guard lock(mutex_);
      stopping_ = true;
      changed_.notify_all();
    }
    if (thread_.joinable()) thread_.join();
  }
  uint64_t acks_written() const { return acks_written_.load(); }

 private:
  void Loop() {
    while (true) {
      v1::IngestResponse response;
      {
        std::unique_lock lock(mutex_);
        changed_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
        if (queue_.empty()) return;
        response = std::move(queue_.front());
        queue_.pop_front();
      }
      if (response.has_ack() && delay_ms_ > 0) {
        std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms_));
      }
      // Counted before the write: once it is on the wire the client may send the next frame
      // before Write returns, and that frame must not look like one too many in flight.
      if (response.has_ack()) ++acks_written_;
      if (!stream_->Write(response)) return;
    }
  }

  IngestStream* stream_;
  int delay_ms_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<v1::IngestResponse> queue_;
  bool stopping_ = false;
  std::atomic<uint64_t> acks_written_{0};
  std::thread thread_;
};

v1::IngestResponse AckResponse(uint64_t seq, bool durable, bool duplicate, std::string rejection) {
  v1::IngestResponse response;
  response.mutable_ack()->set_seq(seq);
  response.mutable_ack()->set_durable(durable);
  response.mutable_ack()->set_duplicate(duplicate);
  response.mutable_ack()->set_rejection(std::move(rejection));
  return response;
}

}  // namespace

struct FakeMapServer::Services {
  struct IngestImpl final : v1::IngestService::Service {
    std::shared_ptr<State> state;

    grpc::Status Ingest(grpc::ServerContext* context, IngestStream* stream) override {
      {
        std::lock_guard lock(state->mutex);
        const auto now = std::chrono::steady_clock::now();
        state->ingest_calls.push_back(now);
        if (state->dropped && now - state->dropped_at <
                                  std::chrono::duration<double>(
                                      state->options.refuse_sessions_after_drop_s)) {
          ++state->refused;
          return {grpc::StatusCode::UNAVAILABLE, "fake: restarting"};
        }
      }
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      v1::IngestRequest request;
      if (!stream->Read(&request)) return grpc::Status::OK;
      if (!request.has_session_start()) {
        return {grpc::StatusCode::FAILED_PRECONDITION, "fake: first message must be session_start"};
      }
      const std::string robot = request.session_start().robot_id();
      v1::IngestResponse accepted;
      {
        std::lock_guard lock(state->mutex);
        state->starts.push_back({robot, request.session_start().map_id(),
                                 request.session_start().resume()});
        accepted.mutable_session_accepted()->set_last_durable_seq(state->last_durable[robot]);
        v1::SessionAccepted* session = accepted.mutable_session_accepted();
        session->set_max_points_per_frame(state->options.max_points_per_frame);
        if (state->options.map_origin) *session->mutable_map_origin() = *state->options.map_origin;
        session->set_max_message_bytes(state->options.max_message_bytes);
        session->set_max_frames_per_s(state->options.max_frames_per_s);
      }
      if (!stream->Write(accepted)) return grpc::Status::OK;
      Acker acker(stream, state->options.ack_delay_ms);
      uint64_t received_here = 0;
      while (stream->Read(&request)) {
        if (!request.has_frame()) {
          acker.Stop();
          return {grpc::StatusCode::FAILED_PRECONDITION, "fake: second session_start"};
        }
        ++received_here;
        const v1::ScanFrame& frame = request.frame();
        bool drop_now = false;
        std::optional<v1::IngestResponse> ack;
        v1::IngestResponse pose;
        {
          std::lock_guard lock(state->mutex);
          ++state->received[frame.seq()];
          const uint64_t in_flight = received_here - acker.acks_written();
          state->max_in_flight = std::max(state->max_in_flight, in_flight);
          uint64_t& last = state->last_durable[robot];
          const FakeServerOptions& o = state->options;
          if (frame.seq() <= last) {
            ++state->duplicates;
            ack = AckResponse(frame.seq(), true, true, "");
          } else if (frame.seq() == o.reject_seq) {
            ack = AckResponse(frame.seq(), false, false, "points: fake rejection of this frame");
          } else {
            state->stored.push_back(frame);
            last = frame.seq();
            const auto stored = static_cast<uint64_t>(state->stored.size());
            const bool may_drop = o.drop_after_stored > 0 && !state->dropped;
            if (!(may_drop && stored + o.withhold_acks_before_drop > o.drop_after_stored)) {
              ack = AckResponse(frame.seq(), true, false, "");
            }
            if (may_drop && stored >= o.drop_after_stored) {
              state->dropped = true;
              state->dropped_at = std::chrono::steady_clock::now();
              drop_now = true;
            }
            v1::PoseEstimate& estimate = state->poses[robot];
            estimate.set_robot_id(robot);
            estimate.set_seq(frame.seq());
            estimate.set_timestamp_s(frame.timestamp_s());
            *estimate.mutable_t_map_sensor() = frame.t_map_sensor();
            estimate.set_source(v1::POSE_SOURCE_PROVIDED);
            *pose.mutable_pose() = estimate;
          }
        }
        if (ack) acker.Push(std::move(*ack));
        if (pose.has_pose()) acker.Push(std::move(pose));
        if (drop_now) {
          acker.Stop();
          return {state->options.drop_code, "fake: stream dropped"};
        }
      }
      acker.Stop();
      return grpc::Status::OK;
    }
  };

  struct MapImpl final : v1::MapService::Service {
    std::shared_ptr<State> state;

    grpc::Status GetRegion(grpc::ServerContext* context, const v1::GetRegionRequest* request,
                           v1::GetRegionResponse* response) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::lock_guard lock(state->mutex);
      state->region_request = *request;
      if (request->map_id() == "missing") return {grpc::StatusCode::NOT_FOUND, "map 'missing'"};
      *response = state->region;
      return grpc::Status::OK;
    }
    grpc::Status GetCostmap(grpc::ServerContext* context, const v1::GetCostmapRequest* request,
                            v1::GetCostmapResponse* response) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::lock_guard lock(state->mutex);
      state->costmap_request = *request;
      *response = state->costmap;
      return grpc::Status::OK;
    }
    grpc::Status StreamChanges(grpc::ServerContext* context, const v1::StreamChangesRequest* request,
                               grpc::ServerWriter<v1::BlockChange>* writer) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::vector<v1::BlockChange> changes;
      {
        std::lock_guard lock(state->mutex);
        changes = state->changes;
      }
      for (const v1::BlockChange& change : changes) {
        if (change.version() > request->since_version() && !writer->Write(change)) break;
      }
      // Live changes would follow: hold the stream until the client cancels (bounded).
      for (int i = 0; i < 500 && !context->IsCancelled(); ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      return grpc::Status::OK;
    }
    grpc::Status ExportMap(grpc::ServerContext* context, const v1::ExportMapRequest* request,
                           grpc::ServerWriter<v1::ExportChunk>* writer) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      if (request->format() == v1::EXPORT_FORMAT_UNSPECIFIED) {
        return {grpc::StatusCode::INVALID_ARGUMENT, "format: unspecified"};
      }
      std::string bytes;
      uint64_t version = 0;
      {
        std::lock_guard lock(state->mutex);
        bytes = state->export_bytes;
        version = state->export_version;
      }
      constexpr size_t kChunk = 1000;
      for (size_t pos = 0; pos < bytes.size(); pos += kChunk) {
        v1::ExportChunk chunk;
        chunk.set_data(bytes.substr(pos, kChunk));
        chunk.set_map_version(version);
        if (!writer->Write(chunk)) break;
      }
      return grpc::Status::OK;
    }
  };

  struct AdminImpl final : v1::AdminService::Service {
    std::shared_ptr<State> state;

    grpc::Status CreateMap(grpc::ServerContext* context, const v1::CreateMapRequest* request,
                           v1::MapInfo* response) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::lock_guard lock(state->mutex);
      if (state->maps.count(request->map_id()) > 0) {
        return {grpc::StatusCode::ALREADY_EXISTS, "map_id: '" + request->map_id() + "' exists"};
      }
      v1::MapInfo& info = state->maps[request->map_id()];
      info.set_map_id(request->map_id());
      *info.mutable_origin() = request->origin();
      info.set_voxel_size_m(request->voxel_size_m() == 0.0 ? 0.2 : request->voxel_size_m());
      info.set_max_range_m(request->max_range_m() == 0.0 ? 80.0 : request->max_range_m());
      info.set_block_size_cells(8);
      *response = info;
      return grpc::Status::OK;
    }
    grpc::Status ListMaps(grpc::ServerContext* context, const v1::ListMapsRequest*,
                          v1::ListMapsResponse* response) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::lock_guard lock(state->mutex);
      for (const auto& [id, info] : state->maps) *response->add_maps() = info;
      return grpc::Status::OK;
    }
    grpc::Status DeleteMap(grpc::ServerContext* context, const v1::DeleteMapRequest* request,
                           v1::DeleteMapResponse*) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::lock_guard lock(state->mutex);
      if (state->maps.erase(request->map_id()) == 0) {
        return {grpc::StatusCode::NOT_FOUND, "map_id: no map '" + request->map_id() + "'"};
      }
      return grpc::Status::OK;
    }
    grpc::Status RegisterRobot(grpc::ServerContext* context, const v1::RegisterRobotRequest* request,
                               v1::RegisterRobotResponse* response) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::lock_guard lock(state->mutex);
      if (state->maps.count(request->map_id()) == 0) {
        return {grpc::StatusCode::NOT_FOUND, "map_id: no map '" + request->map_id() + "'"};
      }
      if (request->role() == v1::ROBOT_ROLE_UNSPECIFIED) {
        return {grpc::StatusCode::INVALID_ARGUMENT, "role: unspecified"};
      }
      v1::RobotInfo& info = state->robots[request->robot_id()];
      info.set_robot_id(request->robot_id());
      info.set_map_id(request->map_id());
      info.set_role(request->role());
      info.set_last_durable_seq(state->last_durable[request->robot_id()]);
      response->set_token("token-" + request->robot_id());
      return grpc::Status::OK;
    }
    grpc::Status ListRobots(grpc::ServerContext* context, const v1::ListRobotsRequest* request,
                            v1::ListRobotsResponse* response) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::lock_guard lock(state->mutex);
      for (const auto& [id, info] : state->robots) {
        if (request->map_id().empty() || request->map_id() == info.map_id()) {
          *response->add_robots() = info;
        }
      }
      return grpc::Status::OK;
    }
  };

  struct LocalizationImpl final : v1::LocalizationService::Service {
    std::shared_ptr<State> state;

    grpc::Status GetPose(grpc::ServerContext* context, const v1::GetPoseRequest* request,
                         v1::PoseEstimate* response) override {
      if (grpc::Status token = state->CheckToken(context); !token.ok()) return token;
      std::lock_guard lock(state->mutex);
      const auto it = state->poses.find(request->robot_id());
      if (it == state->poses.end()) {
        return {grpc::StatusCode::NOT_FOUND, "robot_id: no pose of '" + request->robot_id() + "'"};
      }
      *response = it->second;
      return grpc::Status::OK;
    }
  };

  IngestImpl ingest;
  MapImpl map;
  AdminImpl admin;
  LocalizationImpl localization;
};

StatusOr<std::unique_ptr<FakeMapServer>> FakeMapServer::Start(const FakeServerOptions& options) {
  std::unique_ptr<FakeMapServer> server(new FakeMapServer());
  server->state_ = std::make_shared<State>();
  server->state_->options = options;
  MAPSERVER_RETURN_IF_ERROR(server->Listen());
  return server;
}

Status FakeMapServer::Listen() {
  // New service objects per server: a service is registered with one server for its life.
  services_ = std::make_unique<Services>();
  services_->ingest.state = state_;
  services_->map.state = state_;
  services_->admin.state = state_;
  services_->localization.state = state_;
  const std::string address = "127.0.0.1:" + std::to_string(port_);
  int bound_port = 0;
  grpc::ServerBuilder builder;
  builder.AddListeningPort(address, grpc::InsecureServerCredentials(), &bound_port);
  builder.SetMaxReceiveMessageSize(256 << 20);
  builder.RegisterService(&services_->ingest);
  builder.RegisterService(&services_->map);
  builder.RegisterService(&services_->admin);
  builder.RegisterService(&services_->localization);
  server_ = builder.BuildAndStart();
  if (server_ == nullptr || bound_port == 0) {
    return UnavailableError("fake server: cannot listen on " + address);
  }
  port_ = bound_port;
  return Status::Ok();
}

void FakeMapServer::Stop() {
  if (server_ == nullptr) return;
  // No grace: open streams end at once, as when a server dies.
  server_->Shutdown(std::chrono::system_clock::now());
  server_->Wait();
  server_.reset();
}

Status FakeMapServer::Restart() {
  Stop();
  return Listen();
}

FakeMapServer::~FakeMapServer() {
  if (server_ != nullptr) server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
}

std::string FakeMapServer::target() const { return "127.0.0.1:" + std::to_string(port_); }

std::vector<v1::ScanFrame> FakeMapServer::stored_frames() const {
  std::lock_guard lock(state_->mutex);
  return state_->stored;
}

std::map<uint64_t, int> FakeMapServer::received_counts() const {
  std::lock_guard lock(state_->mutex);
  return state_->received;
}

uint64_t FakeMapServer::duplicates_received() const {
  std::lock_guard lock(state_->mutex);
  return state_->duplicates;
}

uint64_t FakeMapServer::max_in_flight() const {
  std::lock_guard lock(state_->mutex);
  return state_->max_in_flight;
}

std::vector<FakeSessionStart> FakeMapServer::session_starts() const {
  std::lock_guard lock(state_->mutex);
  return state_->starts;
}

std::vector<std::chrono::steady_clock::time_point> FakeMapServer::ingest_call_times() const {
  std::lock_guard lock(state_->mutex);
  return state_->ingest_calls;
}

int FakeMapServer::sessions_refused() const {
  std::lock_guard lock(state_->mutex);
  return state_->refused;
}

std::optional<std::chrono::steady_clock::time_point> FakeMapServer::drop_time() const {
  std::lock_guard lock(state_->mutex);
  if (!state_->dropped) return std::nullopt;
  return state_->dropped_at;
}

void FakeMapServer::SetLastDurableSeq(const std::string& robot_id, uint64_t seq) {
  std::lock_guard lock(state_->mutex);
  state_->last_durable[robot_id] = seq;
}

void FakeMapServer::SetRegionResponse(const v1::GetRegionResponse& response) {
  std::lock_guard lock(state_->mutex);
  state_->region = response;
}

void FakeMapServer::SetCostmapResponse(const v1::GetCostmapResponse& response) {
  std::lock_guard lock(state_->mutex);
  state_->costmap = response;
}

void FakeMapServer::SetChanges(const std::vector<v1::BlockChange>& changes) {
  std::lock_guard lock(state_->mutex);
  state_->changes = changes;
}

void FakeMapServer::SetExport(const std::string& bytes, uint64_t map_version) {
  std::lock_guard lock(state_->mutex);
  state_->export_bytes = bytes;
  state_->export_version = map_version;
}

v1::GetRegionRequest FakeMapServer::last_region_request() const {
  std::lock_guard lock(state_->mutex);
  return state_->region_request;
}

v1::GetCostmapRequest FakeMapServer::last_costmap_request() const {
  std::lock_guard lock(state_->mutex);
  return state_->costmap_request;
}

std::string FakeMapServer::last_authorization() const {
  std::lock_guard lock(state_->mutex);
  return state_->authorization;
}

}  // namespace mapserver::clienttest

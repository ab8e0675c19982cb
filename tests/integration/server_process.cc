#include "tests/integration/server_process.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>
#include <utility>

extern char** environ;

namespace mapserver::integration {
namespace {

using Clock = std::chrono::steady_clock;

std::string Errno(const std::string& what) { return what + ": " + std::strerror(errno); }

ExitStatus FromWaitStatus(int wait_status) {
  ExitStatus status;
  if (WIFEXITED(wait_status)) {
    status.exited = true;
    status.code = WEXITSTATUS(wait_status);
  } else if (WIFSIGNALED(wait_status)) {
    status.signal = WTERMSIG(wait_status);
  }
  return status;
}

Status StdoutTimedOut() {
  return {StatusCode::kDeadlineExceeded, "timed out waiting for the child's stdout"};
}

std::string ReadWholeFile(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  std::ostringstream text;
  text << file.rdbuf();
  return text.str();
}

}  // namespace

std::string BinPath(std::string_view name) {
  const char* dir = std::getenv("MAPSERVER_BIN_DIR");
  const std::string base = (dir != nullptr && *dir != '\0') ? dir : MAPSERVER_DEFAULT_BIN_DIR;
  return base + "/" + std::string(name);
}

std::string ExitStatus::ToString() const {
  if (exited) return "exit code " + std::to_string(code);
  if (signal != 0) {
    const char* name = sigabbrev_np(signal);
    return "killed by signal " + std::to_string(signal) + " (" + (name ? name : "?") + ")";
  }
  return "not exited";
}

StatusOr<std::unique_ptr<ChildProcess>> ChildProcess::Start(const std::string& path,
                                                            const std::vector<std::string>& args,
                                                            const std::string& stderr_path) {
  int out_pipe[2];
  if (pipe2(out_pipe, O_CLOEXEC) != 0) return InternalError(Errno("pipe2"));

  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&actions, out_pipe[1], STDOUT_FILENO);
  posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, stderr_path.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);

  posix_spawnattr_t attributes;
  posix_spawnattr_init(&attributes);
  sigset_t empty;
  sigemptyset(&empty);
  posix_spawnattr_setsigmask(&attributes, &empty);
  sigset_t defaults;
  sigemptyset(&defaults);
  sigaddset(&defaults, SIGTERM);
  sigaddset(&defaults, SIGINT);
  sigaddset(&defaults, SIGPIPE);
  posix_spawnattr_setsigdefault(&attributes, &defaults);
  posix_spawnattr_setflags(&attributes, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);

  std::vector<std::string> storage;
  storage.push_back(path);
  storage.insert(storage.end(), args.begin(), args.end());
  std::vector<char*> argv;
  argv.reserve(storage.size() + 1);
  for (std::string& arg : storage) argv.push_back(arg.data());
  argv.push_back(nullptr);

  pid_t pid = 0;
  const int error = posix_spawn(&pid, path.c_str(), &actions, &attributes, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attributes);
  close(out_pipe[1]);
  if (error != 0) {
    close(out_pipe[0]);
    return InternalError("posix_spawn " + path + ": " + std::strerror(error));
  }
  return std::unique_ptr<ChildProcess>(new ChildProcess(pid, out_pipe[0], stderr_path));
}

ChildProcess::ChildProcess(pid_t pid, int stdout_fd, std::string stderr_path)
    : pid_(pid), stdout_fd_(stdout_fd), stderr_path_(std::move(stderr_path)) {}

ChildProcess::~ChildProcess() {
  Kill();
  if (stdout_fd_ >= 0) close(stdout_fd_);
}

StatusOr<bool> ChildProcess::ReadMore(Clock::time_point deadline) {
  if (stdout_eof_) return false;
  const auto left =
      std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
  if (left <= 0) return StdoutTimedOut();
  pollfd entry{stdout_fd_, POLLIN, 0};
  const int ready = poll(&entry, 1, static_cast<int>(left));
  if (ready < 0) {
    if (errno == EINTR) return true;
    return InternalError(Errno("poll"));
  }
  if (ready == 0) return StdoutTimedOut();
  char chunk[4096];
  const ssize_t n = read(stdout_fd_, chunk, sizeof(chunk));
  if (n < 0) {
    if (errno == EINTR || errno == EAGAIN) return true;
    return InternalError(Errno("read"));
  }
  if (n == 0) {
    stdout_eof_ = true;
    return false;
  }
  buffer_.append(chunk, static_cast<size_t>(n));
  return true;
}

StatusOr<std::string> ChildProcess::ReadLine(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (true) {
    const size_t newline = buffer_.find('\n');
    if (newline != std::string::npos) {
      std::string line = buffer_.substr(0, newline);
      buffer_.erase(0, newline + 1);
      return line;
    }
    auto more = ReadMore(deadline);
    if (!more.ok()) return more.status();
    if (!*more) return OutOfRangeError("stdout closed; partial line: '" + buffer_ + "'");
  }
}

StatusOr<std::string> ChildProcess::ReadAll(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (true) {
    auto more = ReadMore(deadline);
    if (!more.ok()) return more.status();
    if (!*more) break;
  }
  std::string all = std::move(buffer_);
  buffer_.clear();
  return all;
}

std::string ChildProcess::Stderr() const { return ReadWholeFile(stderr_path_); }

Status ChildProcess::Signal(int signal_number) {
  if (reaped_) return FailedPreconditionError("the child has already exited");
  if (kill(pid_, signal_number) != 0) return InternalError(Errno("kill"));
  return Status::Ok();
}

StatusOr<ExitStatus> ChildProcess::Wait(std::chrono::milliseconds timeout) {
  if (reaped_) return exit_status_;
  const auto deadline = Clock::now() + timeout;
  while (true) {
    int wait_status = 0;
    const pid_t result = waitpid(pid_, &wait_status, WNOHANG);
    if (result == pid_) {
      reaped_ = true;
      exit_status_ = FromWaitStatus(wait_status);
      return exit_status_;
    }
    if (result < 0 && errno != EINTR) return InternalError(Errno("waitpid"));
    if (Clock::now() >= deadline) {
      return Status(StatusCode::kDeadlineExceeded, "child " + std::to_string(pid_) +
                                                       " still runs after " +
                                                       std::to_string(timeout.count()) + " ms");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

void ChildProcess::Kill() {
  if (reaped_) return;
  kill(pid_, SIGKILL);
  int wait_status = 0;
  while (waitpid(pid_, &wait_status, 0) < 0 && errno == EINTR) {
  }
  reaped_ = true;
  exit_status_ = FromWaitStatus(wait_status);
}

StatusOr<RunResult> RunProcess(const std::string& path, const std::vector<std::string>& args,
                               const std::string& scratch_dir, std::chrono::milliseconds timeout) {
  static int counter = 0;
  const std::string stderr_path = scratch_dir + "/run" + std::to_string(++counter) + ".stderr";
  auto child = ChildProcess::Start(path, args, stderr_path);
  if (!child.ok()) return child.status();
  const auto deadline = Clock::now() + timeout;
  RunResult result;
  auto out = (*child)->ReadAll(timeout);
  if (!out.ok()) return out.status();  // the destructor kills the child
  result.stdout_text = std::move(*out);
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
  auto exit = (*child)->Wait(std::max(left, std::chrono::milliseconds(0)));
  if (!exit.ok()) return exit.status();
  result.exit = *exit;
  result.stderr_text = (*child)->Stderr();
  return result;
}

std::string TestServerConfig(const std::string& data_dir, std::string_view extra_top_level) {
  std::string config = "{\n";
  config += "  \"data_dir\": \"" + data_dir + "\",\n";
  config +=
      "  \"grpc\": {\"listen_address\": \"127.0.0.1\", \"port\": 0, "
      "\"shutdown_grace_s\": 2.0},\n";
  config += "  \"http\": {\"listen_address\": \"127.0.0.1\", \"port\": 0},\n";
  config += "  \"log\": {\"level\": \"debug\"}";
  if (extra_top_level.find("\"auth\"") == std::string_view::npos) {
    config += std::string(",\n  \"auth\": {\"admin_token\": \"") + kTestAdminToken +
              "\", \"viewer_tokens\": [\"" + kTestViewerToken + "\"]}";
  }
  if (!extra_top_level.empty()) config += ",\n  " + std::string(extra_top_level);
  config += "\n}\n";
  return config;
}

Status ParseListeningLine(const std::string& line, int* grpc_port, int* http_port) {
  static const std::regex kPattern(
      R"(^mapserver listening grpc=127\.0\.0\.1:([0-9]{1,5}) http=127\.0\.0\.1:([0-9]{1,5})$)");
  std::smatch match;
  if (!std::regex_match(line, match, kPattern)) {
    return InvalidArgumentError("not a listening line: '" + line + "'");
  }
  *grpc_port = std::stoi(match[1].str());
  *http_port = std::stoi(match[2].str());
  if (*grpc_port <= 0 || *grpc_port > 65535 || *http_port <= 0 || *http_port > 65535) {
    return InvalidArgumentError("port out of range in '" + line + "'");
  }
  return Status::Ok();
}

StatusOr<std::unique_ptr<ServerProcess>> ServerProcess::Start(
    const std::string& work_dir, const std::string& config_json,
    const std::vector<std::string>& extra_args, std::chrono::milliseconds timeout) {
  const std::string config_path = work_dir + "/mapserver.json";
  {
    std::ofstream file(config_path, std::ios::binary | std::ios::trunc);
    file << config_json;
    if (!file) return InternalError("cannot write " + config_path);
  }
  std::vector<std::string> args = {"--config", config_path};
  args.insert(args.end(), extra_args.begin(), extra_args.end());
  auto child = ChildProcess::Start(BinPath("mapserver"), args, work_dir + "/mapserver.stderr");
  if (!child.ok()) return child.status();

  std::unique_ptr<ServerProcess> server(new ServerProcess());
  server->process_ = std::move(*child);
  auto line = server->process_->ReadLine(timeout);
  if (!line.ok()) {
    // Give a dying server a moment, so that its exit code and last words are in the message.
    auto exit = server->process_->Wait(std::chrono::milliseconds(5000));
    return Status(line.status().code(),
                  "mapserver did not report its ports: " + line.status().message() + "; " +
                      (exit.ok() ? exit->ToString() : std::string("still running")) +
                      "; stderr:\n" + server->process_->Stderr());
  }
  server->listening_line_ = *line;
  MAPSERVER_RETURN_IF_ERROR(ParseListeningLine(*line, &server->grpc_port_, &server->http_port_));
  return server;
}

std::string ServerProcess::grpc_target() const { return "127.0.0.1:" + std::to_string(grpc_port_); }

StatusOr<ExitStatus> ServerProcess::Stop(int signal_number, std::chrono::milliseconds timeout) {
  MAPSERVER_RETURN_IF_ERROR(process_->Signal(signal_number));
  return process_->Wait(timeout);
}

StatusOr<int> UnusedLocalPort() {
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return InternalError(Errno("socket"));
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  socklen_t length = sizeof(address);
  // sockaddr_in and sockaddr are layout-compatible by the sockets API's design.
  auto* generic = reinterpret_cast<sockaddr*>(&address);
  if (bind(fd, generic, sizeof(address)) != 0 || getsockname(fd, generic, &length) != 0) {
    const Status status = InternalError(Errno("bind"));
    close(fd);
    return status;
  }
  close(fd);
  return static_cast<int>(ntohs(address.sin_port));
}

uint64_t WaitForMapVersion(const ::mapserver::client::MapClient& client, const std::string& map_id, uint64_t scans,
                           std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  uint64_t version = 0;
  while (Clock::now() < deadline) {
    ::mapserver::client::RegionQuery q;
    q.map_id = map_id;
    q.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
    if (auto r = client.GetRegion(q); r.ok()) version = r->map_version;
    if (version >= scans) return version;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return version;
}

}  // namespace mapserver::integration

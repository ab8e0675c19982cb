#include "tests/testdata/nats_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <thread>
#include <vector>

// GCC 12 reports a false -Wrestrict inside std::operator+(const char*, std::string&&) when
// inlined (GCC bug 105329).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wrestrict"
#endif

extern char** environ;

namespace mapserver::testdata {
namespace {

std::string NatsServerBinary() {
  if (const char* env = std::getenv("MAPSERVER_NATS_SERVER"); env != nullptr && *env != '\0') return env;
  for (const char* path : {"/usr/sbin/nats-server", "/usr/bin/nats-server"}) {
    if (access(path, X_OK) == 0) return path;
  }
  return "";
}

// `n` distinct ports of 127.0.0.1 free a moment ago (the kernel's picks for port 0, all bound
// at once so that none is handed out twice); -1 entries when a bind failed.
std::vector<int> FreePorts(int n) {
  std::vector<int> fds, ports;
  for (int i = 0; i < n; ++i) {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof(addr);
    int port = -1;
    if (fd >= 0 && bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
        getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
      port = ntohs(addr.sin_port);
    }
    fds.push_back(fd);
    ports.push_back(port);
  }
  for (const int fd : fds) {
    if (fd >= 0) close(fd);
  }
  return ports;
}

int FreePort() { return FreePorts(1).front(); }

bool Accepts(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return false;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = htons(static_cast<uint16_t>(port));
  const bool ok = connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0;
  close(fd);
  return ok;
}

}  // namespace

namespace {

// Spawns nats-server with `extra` arguments on client `port`, storing under `store_dir`, and
// waits until it accepts clients.
StatusOr<pid_t> Spawn(const std::string& store_dir, int port, const std::vector<std::string>& extra) {
  const std::string binary = NatsServerBinary();
  if (binary.empty()) {
    return FailedPreconditionError("nats-server not found (set MAPSERVER_NATS_SERVER or run deploy/install-deps.sh)");
  }
  std::error_code ec;
  std::filesystem::create_directories(store_dir, ec);
  if (ec) return UnavailableError("cannot create '" + store_dir + "': " + ec.message());
  const std::string log = store_dir + "/nats-server.log";
  std::vector<std::string> args = {binary, "-js", "-a", "127.0.0.1", "-p", std::to_string(port), "-sd", store_dir,
                                   "-l", log};
  args.insert(args.end(), extra.begin(), extra.end());
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
  pid_t pid = -1;
  const int spawned = posix_spawn(&pid, binary.c_str(), &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (spawned != 0) return UnavailableError("cannot start " + binary + ": error " + std::to_string(spawned));
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(15);
  while (!Accepts(port)) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) {
      return UnavailableError(binary + " exited before accepting clients on port " + std::to_string(port) + " (see " + log + ")");
    }
    if (std::chrono::steady_clock::now() > deadline) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      return UnavailableError(binary + " did not accept clients on port " + std::to_string(port) + " within 15 s");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return pid;
}

}  // namespace

StatusOr<std::unique_ptr<NatsServer>> NatsServer::Start(const std::string& store_dir, int requested_port) {
  const int port = requested_port > 0 ? requested_port : FreePort();
  if (port <= 0) return UnavailableError("no free port on 127.0.0.1");
  StatusOr<pid_t> pid = Spawn(store_dir, port, {});
  if (!pid.ok()) return pid.status();
  return std::unique_ptr<NatsServer>(new NatsServer(*pid, port, store_dir, {}));
}

StatusOr<std::vector<std::unique_ptr<NatsServer>>> NatsServer::StartCluster(const std::string& base_dir, int servers) {
  const std::vector<int> ports = FreePorts(2 * servers);
  if (std::any_of(ports.begin(), ports.end(), [](int p) { return p <= 0; })) return UnavailableError("no free port on 127.0.0.1");
  const std::vector<int> client_ports(ports.begin(), ports.begin() + servers), route_ports(ports.begin() + servers, ports.end());
  std::vector<std::unique_ptr<NatsServer>> cluster;
  for (int i = 0; i < servers; ++i) {
    std::string routes;
    for (int j = 0; j < servers; ++j) {
      if (j == i) continue;
      if (!routes.empty()) routes += ",";
      routes += "nats://127.0.0.1:" + std::to_string(route_ports[static_cast<size_t>(j)]);
    }
    const std::string store_dir = base_dir + "/n" + std::to_string(i);
    std::vector<std::string> extra{"-n", "n" + std::to_string(i), "--cluster_name", "mapserver-test", "--cluster",
                                   "nats://127.0.0.1:" + std::to_string(route_ports[static_cast<size_t>(i)]),
                                   "--routes", routes};
    StatusOr<pid_t> pid = Spawn(store_dir, client_ports[static_cast<size_t>(i)], extra);
    if (!pid.ok()) return pid.status();
    cluster.push_back(std::unique_ptr<NatsServer>(
        new NatsServer(*pid, client_ports[static_cast<size_t>(i)], store_dir, std::move(extra))));
  }
  return cluster;
}

std::string NatsServer::UrlsOf(const std::vector<std::unique_ptr<NatsServer>>& cluster) {
  std::string out;
  for (const auto& server : cluster) {
    if (server == nullptr) continue;
    if (!out.empty()) out += ",";
    out += server->url();
  }
  return out;
}

void NatsServer::Kill() {
  if (pid_ <= 0) return;
  kill(pid_, SIGKILL);
  int status = 0;
  waitpid(pid_, &status, 0);
  pid_ = -1;
}

Status NatsServer::Restart() {
  if (pid_ > 0) return FailedPreconditionError("nats-server on port " + std::to_string(port_) + " still runs");
  StatusOr<pid_t> pid = Spawn(store_dir_, port_, extra_);
  if (!pid.ok()) return pid.status();
  pid_ = *pid;
  return Status::Ok();
}

NatsServer::~NatsServer() {
  if (pid_ <= 0) return;
  kill(pid_, SIGTERM);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  int status = 0;
  while (waitpid(pid_, &status, WNOHANG) != pid_) {
    if (std::chrono::steady_clock::now() > deadline) {
      kill(pid_, SIGKILL);
      waitpid(pid_, &status, 0);
      return;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

}  // namespace mapserver::testdata

#include "tests/testdata/nats_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <thread>
#include <vector>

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

// A port of 127.0.0.1 free a moment ago (the kernel's pick for port 0).
int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  int port = -1;
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  close(fd);
  return port;
}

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

StatusOr<std::unique_ptr<NatsServer>> NatsServer::Start(const std::string& store_dir, int requested_port) {
  const std::string binary = NatsServerBinary();
  if (binary.empty()) {
    return FailedPreconditionError("nats-server not found (set MAPSERVER_NATS_SERVER or run deploy/install-deps.sh)");
  }
  std::error_code ec;
  std::filesystem::create_directories(store_dir, ec);
  if (ec) return UnavailableError("cannot create '" + store_dir + "': " + ec.message());
  const int port = requested_port > 0 ? requested_port : FreePort();
  if (port <= 0) return UnavailableError("no free port on 127.0.0.1");
  const std::string log = store_dir + "/nats-server.log";
  std::vector<std::string> args = {binary, "-js", "-a", "127.0.0.1", "-p", std::to_string(port), "-sd", store_dir,
                                   "-l", log};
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
  std::unique_ptr<NatsServer> server(new NatsServer(pid, port));
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(15);
  while (!Accepts(port)) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) {
      server->pid_ = -1;
      return UnavailableError(binary + " exited before accepting clients on port " + std::to_string(port) + " (see " + log + ")");
    }
    if (std::chrono::steady_clock::now() > deadline) {
      return UnavailableError(binary + " did not accept clients on port " + std::to_string(port) + " within 15 s");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return server;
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

// Child processes for integration tests: the real `mapserver` and `mapctl` binaries, started
// with posix_spawn, with bounded waits everywhere so that no test can hang.
//
// `ChildProcess` is the generic part (stdout piped, stderr to a file, signals, wait with a
// timeout, SIGKILL on destruction); `ServerProcess` starts a mapserver on free ports with its
// own config and data dir and parses the ports it prints; `RunProcess` runs a command to
// completion. Later crash tests (kill -9, restart) build on these.
// Thread-safety: each object belongs to one test thread.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <csignal>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "client/map_client.h"
#include "common/status.h"

namespace mapserver::integration {

// Generous bounds: a loaded CI machine with sanitizers is slow, a hang must still end.
inline constexpr std::chrono::milliseconds kStartTimeout{30000};
inline constexpr std::chrono::milliseconds kExitTimeout{15000};

// Path of a binary built by this project: $MAPSERVER_BIN_DIR/<name>, or the build's bin folder
// compiled in when the variable is unset.
std::string BinPath(std::string_view name);

// How a child ended.
struct ExitStatus {
  bool exited = false;  // exited normally with `code`
  int code = -1;
  int signal = 0;  // killed by this signal when !exited
  bool ExitedWith(int expected_code) const { return exited && code == expected_code; }
  std::string ToString() const;  // "exit code 2" or "killed by signal 9 (KILL)"
};

class ChildProcess {
 public:
  // Starts `path` with `args` (argv[1...]). stdin is /dev/null, stdout a pipe (ReadLine,
  // ReadAll), stderr the file `stderr_path` (a file rather than a pipe, so a chatty child never
  // blocks on a full pipe nobody reads). Signal mask and SIGTERM/SIGINT/SIGPIPE handlers are
  // reset to defaults in the child.
  static StatusOr<std::unique_ptr<ChildProcess>> Start(const std::string& path,
                                                       const std::vector<std::string>& args,
                                                       const std::string& stderr_path);

  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;
  // Kills (SIGKILL) and reaps the child if it still runs.
  ~ChildProcess();

  pid_t pid() const { return pid_; }

  // The next line of stdout, without its '\n'. DEADLINE_EXCEEDED when none is complete within
  // `timeout`; OUT_OF_RANGE when stdout closed first (the partial line is in the message).
  StatusOr<std::string> ReadLine(std::chrono::milliseconds timeout);
  // Everything on stdout until it closes. DEADLINE_EXCEEDED when it stays open longer.
  StatusOr<std::string> ReadAll(std::chrono::milliseconds timeout);
  // What the child has written to stderr so far.
  std::string Stderr() const;

  Status Signal(int signal_number);
  // Waits until the child exits. DEADLINE_EXCEEDED (the child still runs) after `timeout`.
  StatusOr<ExitStatus> Wait(std::chrono::milliseconds timeout);
  // SIGKILL and reap; no-op once reaped.
  void Kill();
  bool reaped() const { return reaped_; }

 private:
  ChildProcess(pid_t pid, int stdout_fd, std::string stderr_path);

  // Reads what stdout has within `timeout` into buffer_; false at EOF.
  StatusOr<bool> ReadMore(std::chrono::steady_clock::time_point deadline);

  pid_t pid_;
  int stdout_fd_;
  std::string stderr_path_;
  std::string buffer_;
  bool stdout_eof_ = false;
  bool reaped_ = false;
  ExitStatus exit_status_;
};

// The outcome of RunProcess.
struct RunResult {
  ExitStatus exit;
  std::string stdout_text;
  std::string stderr_text;
};

// Runs `path args...` to completion (stderr through a file in `scratch_dir`). The child is
// killed and DEADLINE_EXCEEDED returned when it takes longer than `timeout`.
StatusOr<RunResult> RunProcess(const std::string& path, const std::vector<std::string>& args,
                               const std::string& scratch_dir,
                               std::chrono::milliseconds timeout = kExitTimeout);

// The tokens of TestServerConfig (auth on, as in production).
inline constexpr const char* kTestAdminToken = "test-admin-token-0123456789";
inline constexpr const char* kTestViewerToken = "test-viewer-token-0123456789";

// Client options with `token` and a 10 s deadline per call.
inline ::mapserver::client::ClientOptions WithToken(const std::string& token) {
  ::mapserver::client::ClientOptions options;
  options.token = token;
  return options;
}

// A config for tests: gRPC and HTTP on 127.0.0.1 with port 0 (free ports), the given data dir,
// a short shutdown grace, debug logging and auth with kTestAdminToken / kTestViewerToken
// (unless `extra_top_level` has its own "auth" section). `extra_top_level` is spliced into the top-level
// object as more members (e.g. R"("pipeline": {"workers": 1})"), empty for none.
std::string TestServerConfig(const std::string& data_dir, std::string_view extra_top_level = "");

// A running mapserver.
class ServerProcess {
 public:
  // Writes `config_json` to `work_dir`/mapserver.json, starts `mapserver --config` on it plus
  // `extra_args`, and waits for the line "mapserver listening grpc=H:P http=H:P". On failure
  // (the child exited, or no line within `timeout`) the status message carries its stderr.
  static StatusOr<std::unique_ptr<ServerProcess>> Start(
      const std::string& work_dir, const std::string& config_json,
      const std::vector<std::string>& extra_args = {},
      std::chrono::milliseconds timeout = kStartTimeout);

  int grpc_port() const { return grpc_port_; }
  int http_port() const { return http_port_; }
  // "127.0.0.1:<grpc_port>", for channels and `mapctl --server`.
  std::string grpc_target() const;
  const std::string& listening_line() const { return listening_line_; }
  ChildProcess& process() { return *process_; }

  // Sends `signal_number` and waits for the exit.
  StatusOr<ExitStatus> Stop(int signal_number = SIGTERM,
                            std::chrono::milliseconds timeout = kExitTimeout);

 private:
  ServerProcess() = default;

  std::unique_ptr<ChildProcess> process_;
  std::string listening_line_;
  int grpc_port_ = 0;
  int http_port_ = 0;
};

// Polls until map `map_id` holds `scans` scans (its version counts commits) or `timeout`
// passes; the version last seen.
uint64_t WaitForMapVersion(const ::mapserver::client::MapClient& client, const std::string& map_id, uint64_t scans,
                           std::chrono::milliseconds timeout);

// Parses "mapserver listening grpc=HOST:PORT http=HOST:PORT"; INVALID_ARGUMENT otherwise.
Status ParseListeningLine(const std::string& line, int* grpc_port, int* http_port);

// A TCP port on 127.0.0.1 that nothing listens on (bound once, then released; another process
// could take it in between, which tests accept).
StatusOr<int> UnusedLocalPort();

}  // namespace mapserver::integration

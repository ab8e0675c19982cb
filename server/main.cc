// mapserver: the fleet map server. Loads the config, starts gRPC and HTTP, prints the bound
// ports on one stdout line, and runs until SIGTERM or SIGINT.
//
// Exit codes: 0 after a clean shutdown (or --help), 1 when start-up fails (a port in use, an
// uncreatable data_dir), 2 for a bad command line or config (nothing is started).

// GCC 12 reports a false "potential null pointer dereference" inside libstdc++ code inlined into
// CLI11 (CLI::detail::split); silence it for the CLI11 header only, our code stays checked.
// It must stay the first include, so that the libstdc++ headers it pulls in are covered too.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnull-dereference"
#include <CLI/CLI.hpp>
#pragma GCC diagnostic pop
#include <pthread.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <optional>
#include <string>

#include "server/config.h"
#include "server/server.h"

namespace {

constexpr int kExitStartFailed = 1;
constexpr int kExitBadConfig = 2;

spdlog::level::level_enum ToSpdlogLevel(mapserver::LogLevel level) {
  switch (level) {
    case mapserver::LogLevel::kTrace:
      return spdlog::level::trace;
    case mapserver::LogLevel::kDebug:
      return spdlog::level::debug;
    case mapserver::LogLevel::kInfo:
      return spdlog::level::info;
    case mapserver::LogLevel::kWarn:
      return spdlog::level::warn;
    case mapserver::LogLevel::kError:
      return spdlog::level::err;
    case mapserver::LogLevel::kCritical:
      return spdlog::level::critical;
    case mapserver::LogLevel::kOff:
      return spdlog::level::off;
  }
  return spdlog::level::info;
}

int Run(int argc, char** argv) {
  // Block the shutdown signals before any thread exists so that every thread inherits the
  // mask and only the sigwait below receives them.
  sigset_t shutdown_signals;
  sigemptyset(&shutdown_signals);
  sigaddset(&shutdown_signals, SIGTERM);
  sigaddset(&shutdown_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &shutdown_signals, nullptr);
  // A closed stdout or a vanished HTTP peer must give EPIPE, not kill the server.
  std::signal(SIGPIPE, SIG_IGN);

  spdlog::set_default_logger(spdlog::stderr_color_mt("mapserver"));
  spdlog::set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%^%l%$] %v");

  CLI::App app{
      "mapserver: the fleet map server. Robots stream LiDAR scans and odometry over gRPC; "
      "planners and viewers query poses, map regions, changes and routes over gRPC and HTTP."};
  app.footer(
      "Settings come from the defaults, then --config, then the options above. At start-up "
      "the bound ports are printed on one stdout line:\n"
      "  mapserver listening grpc=HOST:PORT http=HOST:PORT\n"
      "SIGTERM or SIGINT shut the server down cleanly.\n"
      "Exit codes: 0 clean shutdown, 1 start-up failure (port in use, data_dir not creatable), "
      "2 bad command line or config.");

  std::string config_path;
  std::string data_dir;
  int64_t grpc_port = 0;
  int64_t http_port = 0;
  std::string log_level;
  app.add_option("--config", config_path,
                 "JSON config file (comments allowed; see deploy/mapserver.example.json). "
                 "Without it, the built-in defaults are used.")
      ->type_name("FILE");
  app.add_option("--data-dir", data_dir,
                 "Directory for maps, scan logs and registrations; created when missing "
                 "(config data_dir, default ./var).")
      ->type_name("DIR");
  app.add_option("--grpc-port", grpc_port,
                 "gRPC TCP port, 0 picks a free one (config grpc.port, default 50051).")
      ->type_name("PORT");
  app.add_option("--http-port", http_port,
                 "HTTP TCP port, 0 picks a free one (config http.port, default 8080).")
      ->type_name("PORT");
  app.add_option("--log-level", log_level,
                 "Log level on stderr: trace, debug, info, warn, error, critical or off "
                 "(config log.level, default info).")
      ->type_name("LEVEL");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);  // prints help, or the error with a hint
    return code == 0 ? 0 : kExitBadConfig;
  }

  mapserver::ConfigOverrides overrides;
  if (app.count("--data-dir") > 0) overrides.data_dir = data_dir;
  if (app.count("--grpc-port") > 0) overrides.grpc_port = grpc_port;
  if (app.count("--http-port") > 0) overrides.http_port = http_port;
  if (app.count("--log-level") > 0) overrides.log_level = log_level;
  std::optional<std::string> path;
  if (app.count("--config") > 0) path = config_path;

  auto config = mapserver::LoadServerConfig(path, overrides);
  if (!config.ok()) {
    spdlog::error("bad configuration: {}", config.status().message());
    return kExitBadConfig;
  }
  // The dynamics estimator must build with its models before anything listens.
  if (auto estimator = mapserver::dynamics::MakeDynamicsEstimator(config->dynamics); !estimator.ok()) {
    spdlog::error("bad configuration: dynamics: {}", estimator.status().message());
    return kExitBadConfig;
  }
  spdlog::set_level(ToSpdlogLevel(config->log.level));
  {
    // Never log secrets: tokens are shown as whether they are set.
    mapserver::ServerConfig shown = *config;
    if (!shown.auth.admin_token.empty()) shown.auth.admin_token = "(set)";
    for (std::string& token : shown.auth.viewer_tokens) token = "(set)";
    spdlog::info("configuration: {}", mapserver::ServerConfigToJson(shown));
  }

  auto server = mapserver::MapServer::Start(*config);
  if (!server.ok()) {
    spdlog::error("start-up failed: {}", server.status().ToString());
    return kExitStartFailed;
  }
  std::printf("mapserver listening grpc=%s http=%s\n", (*server)->grpc_endpoint().c_str(),
              (*server)->http_endpoint().c_str());
  std::fflush(stdout);

  int signal_number = 0;
  if (sigwait(&shutdown_signals, &signal_number) != 0) {
    spdlog::error("sigwait failed; shutting down");
  } else {
    spdlog::info("received SIG{}, shutting down", sigabbrev_np(signal_number));
  }
  (*server)->Shutdown();
  spdlog::info("mapserver shut down cleanly");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  // Errors are values inside; this only keeps a surprise (e.g. std::bad_alloc) from ending the
  // process without a word.
  try {
    return Run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mapserver: unexpected error: %s\n", e.what());
    return 1;
  }
}

// mapctl: command line client of the map server, on top of MapClient.
//
// Exit codes: 0 success (for `health`: the service is SERVING), 1 the server answered
// otherwise or could not be reached, 2 bad command line.

// GCC 12 reports a false "potential null pointer dereference" inside libstdc++ code inlined into
// CLI11 (CLI::detail::split); silence it for the CLI11 header only, our code stays checked.
// It must stay the first include, so that the libstdc++ headers it pulls in are covered too.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnull-dereference"
#include <CLI/CLI.hpp>
#pragma GCC diagnostic pop

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>

#include "client/map_client.h"

namespace {

constexpr int kExitFailure = 1;
constexpr int kExitUsage = 2;

struct GlobalOptions {
  std::string server = "127.0.0.1:50051";
  std::string token;
  double timeout_s = 10.0;
};

mapserver::StatusOr<mapserver::MapClient> Connect(const GlobalOptions& global) {
  mapserver::ClientOptions options;
  options.token = global.token;
  options.timeout_s = global.timeout_s;
  return mapserver::MapClient::Connect(global.server, options);
}

void PrintError(const char* command, const mapserver::Status& status) {
  std::fprintf(stderr, "mapctl %s: %s\n", command, status.ToString().c_str());
}

int RunHealth(const GlobalOptions& global, const std::string& service) {
  auto client = Connect(global);
  if (!client.ok()) {
    PrintError("health", client.status());
    return kExitFailure;
  }
  const auto state = client->Health(service);
  if (!state.ok()) {
    PrintError("health", state.status());
    return kExitFailure;
  }
  std::printf("%s\n", std::string(mapserver::HealthStateName(*state)).c_str());
  return *state == mapserver::HealthState::kServing ? 0 : kExitFailure;
}

int Run(int argc, char** argv) {
  CLI::App app{"mapctl: command line client of the fleet map server (gRPC)."};
  app.footer(
      "Exit codes: 0 success, 1 the server answered otherwise or could not be reached, "
      "2 bad command line.");
  app.require_subcommand(1);
  // Global options are accepted before and after the subcommand.
  app.fallthrough();

  GlobalOptions global;
  app.add_option("--server", global.server, "Server gRPC address host:port")
      ->type_name("HOST:PORT")
      ->capture_default_str();
  app.add_option("--token", global.token,
                 "Bearer token sent with every call (from AdminService.RegisterRobot); also "
                 "read from $MAPSERVER_TOKEN, which keeps it out of the process list")
      ->type_name("TOKEN")
      ->envname("MAPSERVER_TOKEN");
  app.add_option("--timeout-s", global.timeout_s, "Deadline of each call in seconds")
      ->type_name("SECONDS")
      ->check(
          [](const std::string& text) -> std::string {
            char* end = nullptr;
            const double value = std::strtod(text.c_str(), &end);
            if (end == text.c_str() || *end != '\0' || !(value > 0.0) || !std::isfinite(value)) {
              return "expected a positive number of seconds, got " + text;
            }
            return "";
          },
          "POSITIVE")
      ->capture_default_str();

  std::string service;
  CLI::App* health = app.add_subcommand(
      "health",
      "Ask the server's grpc.health.v1 service; prints SERVING, NOT_SERVING, SERVICE_UNKNOWN "
      "or UNKNOWN and exits 0 only for SERVING");
  health
      ->add_option("--service", service,
                   "Fully qualified service to ask about, e.g. mapserver.v1.IngestService; "
                   "empty (the default) asks about the server as a whole")
      ->type_name("NAME");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);  // prints help, or the error with a hint
    return code == 0 ? 0 : kExitUsage;
  }

  if (health->parsed()) return RunHealth(global, service);
  return kExitUsage;  // unreachable: require_subcommand(1)
}

}  // namespace

int main(int argc, char** argv) {
  // Errors are values inside; this only keeps a surprise (e.g. std::bad_alloc) from ending the
  // process without a word.
  try {
    return Run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mapctl: unexpected error: %s\n", e.what());
    return 1;
  }
}

// Unit tests of server/config: typed defaults, strict validation with messages naming the key,
// command-line overrides, and the example config documenting every key.

#include "server/config.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

using json = nlohmann::json;

// The message of a failed ApplyConfigJson on defaults, "" on success.
std::string ErrorOf(const std::string& text) {
  ServerConfig config;
  const Status status = ApplyConfigJson(text, &config);
  if (status.ok()) return "";
  EXPECT_EQ(status.code(), StatusCode::kInvalidArgument);
  return status.message();
}

void CollectLeafKeys(const json& object, const std::string& prefix,
                     std::vector<std::string>* keys) {
  for (const auto& [key, value] : object.items()) {
    if (value.is_object()) {
      CollectLeafKeys(value, prefix + key + ".", keys);
    } else {
      keys->push_back(prefix + key);
    }
  }
}

TEST(ServerConfigTest, DefaultsAreValidAndAsDocumented) {
  const ServerConfig config;
  EXPECT_EQ(config.data_dir, "./var");
  EXPECT_EQ(config.grpc.listen_address, "127.0.0.1");
  EXPECT_EQ(config.grpc.port, 50051);
  EXPECT_EQ(config.http.port, 8080);
  EXPECT_EQ(config.log.level, LogLevel::kInfo);
  EXPECT_EQ(config.pipeline.workers, 2);
  EXPECT_EQ(config.pipeline.estimate_workers, 0);
  EXPECT_EQ(config.pipeline.inference_threads, 1);
  EXPECT_EQ(config.limits.max_points_per_frame, 500000);
  EXPECT_EQ(config.maps.ray_tracing, "end_cell");
  EXPECT_TRUE(ValidateServerConfig(config).ok());
  auto loaded = LoadServerConfig(std::nullopt, {});
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(ServerConfigToJson(*loaded), ServerConfigToJson(config));
}

TEST(ServerConfigTest, AppliesEveryKeyAndAllowsComments) {
  ServerConfig config;
  const Status status = ApplyConfigJson(R"(
    // a comment
    {
      "data_dir": "/srv/maps", /* another */
      "grpc": {"listen_address": "0.0.0.0", "port": 0, "max_message_bytes": 16777216,
               "shutdown_grace_s": 1.5},
      "http": {"listen_address": "::", "port": 9000, "threads": 8},
      "log": {"level": "debug"},
      "pipeline": {"workers": 4, "estimate_workers": 3, "inference_threads": 2},
      "limits": {"max_points_per_frame": 200000}
    })",
                                        &config);
  ASSERT_TRUE(status.ok()) << status.ToString();
  EXPECT_EQ(config.data_dir, "/srv/maps");
  EXPECT_EQ(config.grpc.listen_address, "0.0.0.0");
  EXPECT_EQ(config.grpc.port, 0);
  EXPECT_EQ(config.grpc.max_message_bytes, 16777216);
  EXPECT_DOUBLE_EQ(config.grpc.shutdown_grace_s, 1.5);
  EXPECT_EQ(config.http.listen_address, "::");
  EXPECT_EQ(config.http.port, 9000);
  EXPECT_EQ(config.http.threads, 8);
  EXPECT_EQ(config.log.level, LogLevel::kDebug);
  EXPECT_EQ(config.pipeline.workers, 4);
  EXPECT_EQ(config.pipeline.estimate_workers, 3);
  EXPECT_EQ(config.pipeline.inference_threads, 2);
  EXPECT_EQ(config.limits.max_points_per_frame, 200000);
}

TEST(ServerConfigTest, AbsentKeysKeepTheirDefaults) {
  ServerConfig config;
  ASSERT_TRUE(ApplyConfigJson(R"({"grpc": {"port": 1234}})", &config).ok());
  EXPECT_EQ(config.grpc.port, 1234);
  EXPECT_EQ(config.grpc.listen_address, "127.0.0.1");
  EXPECT_EQ(config.http.port, 8080);
}

TEST(ServerConfigTest, UnknownKeysAreErrorsNamingTheFullKey) {
  EXPECT_EQ(ErrorOf(R"({"grpc": {"prot": 1}})").rfind("grpc.prot: unknown key", 0), 0u)
      << ErrorOf(R"({"grpc": {"prot": 1}})");
  EXPECT_EQ(ErrorOf(R"({"datadir": "x"})").rfind("datadir: unknown key", 0), 0u);
  EXPECT_NE(ErrorOf(R"({"log": {"level": "info", "file": "x"}})").find("log.file: unknown key"),
            std::string::npos);
  // The message lists what is known there.
  EXPECT_NE(ErrorOf(R"({"http": {"adress": "x"}})").find("listen_address"), std::string::npos);
}

TEST(ServerConfigTest, DynamicsEstimatorIsChosenByNameAndChecked) {
  ServerConfig config;
  ASSERT_TRUE(ApplyConfigJson(R"({"dynamics": {"estimator": "forest-3class", "model_dir": "/models"}})", &config).ok());
  EXPECT_EQ(config.dynamics.estimator, "forest-3class");
  EXPECT_EQ(config.dynamics.model_dir, "/models");
  EXPECT_TRUE(config.dynamics.cnn_output_block_in_cpp);
  ASSERT_TRUE(ApplyConfigJson(R"({"dynamics": {"cnn_output_block_in_cpp": false}})", &config).ok());
  EXPECT_FALSE(config.dynamics.cnn_output_block_in_cpp);
  const Status not_bool = ApplyConfigJson(R"({"dynamics": {"cnn_output_block_in_cpp": "yes"}})", &config);
  EXPECT_EQ(not_bool.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(not_bool.message().find("dynamics.cnn_output_block_in_cpp"), std::string::npos) << not_bool.message();
  EXPECT_NE(ErrorOf(R"({"dynamics": {"estimator": "magic"}})").find("dynamics.estimator: expected one of all-static"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"dynamics": {"motion_prior": {"max_keyframes": 99}}})").find("dynamics.motion_prior.max_keyframes"),
            std::string::npos);
}

TEST(ServerConfigTest, DynamicsRangeImageIsTheSensorsGeometryAndChecked) {
  ServerConfig config;
  ASSERT_TRUE(ApplyConfigJson(R"({"dynamics": {"range_image": {"height": 16, "width": 1800, "fov_up_deg": 15,
                                  "fov_down_deg": -15}}})",
                              &config)
                  .ok());
  EXPECT_EQ(config.dynamics.image.height, 16);
  EXPECT_EQ(config.dynamics.image.width, 1800);
  EXPECT_EQ(config.dynamics.image.fov_up_deg, 15.0);
  EXPECT_EQ(config.dynamics.image.fov_down_deg, -15.0);
  EXPECT_EQ(config.dynamics.image.rows, "elevation");
  ASSERT_TRUE(ApplyConfigJson(R"({"dynamics": {"range_image": {"rows": "ring_bottom_first"}}})", &config).ok());
  EXPECT_EQ(config.dynamics.image.rows, "ring_bottom_first");
  EXPECT_NE(ErrorOf(R"({"dynamics": {"range_image": {"rows": "rings"}}})").find("dynamics.range_image.rows"),
            std::string::npos);
  EXPECT_TRUE(ValidateServerConfig(config).ok());
  EXPECT_NE(ErrorOf(R"({"dynamics": {"range_image": {"height": 0}}})").find("dynamics.range_image.height"),
            std::string::npos);
  config.dynamics.image.fov_down_deg = 20.0;
  const Status inverted = ValidateServerConfig(config);
  EXPECT_EQ(inverted.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(inverted.message().find("dynamics.range_image.fov_up_deg"), std::string::npos) << inverted.message();
}

TEST(ServerConfigTest, MapMemoryBudgetTakesBytesBeyond32BitsAndZeroMeansHalfTheMachine) {
  ServerConfig config;
  EXPECT_EQ(config.maps.memory_budget_bytes, 0);
  ASSERT_TRUE(ApplyConfigJson(R"({"maps": {"memory_budget_bytes": 68719476736}})", &config).ok());
  EXPECT_EQ(config.maps.memory_budget_bytes, int64_t{64} << 30);
  EXPECT_EQ(MemoryBudgetBytes(config.maps.memory_budget_bytes), size_t{64} << 30);
  EXPECT_NE(ErrorOf(R"({"maps": {"memory_budget_bytes": -1}})").find("maps.memory_budget_bytes: expected integer in [0, "),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"maps": {"memory_budget_bytes": "1G"}})").find("maps.memory_budget_bytes"), std::string::npos);
  // 0: half of what the machine (or the container) has, so never 0 and never all of it.
  const size_t machine = static_cast<size_t>(sysconf(_SC_PHYS_PAGES)) * static_cast<size_t>(sysconf(_SC_PAGE_SIZE));
  EXPECT_GT(MemoryBudgetBytes(0), 0u);
  EXPECT_LE(MemoryBudgetBytes(0), machine / 2);
}

TEST(ServerConfigTest, MapRayTracingIsChosenByNameAndChecked) {
  ServerConfig config;
  ASSERT_TRUE(ApplyConfigJson(R"({"maps": {"ray_tracing": "every_ray"}})", &config).ok());
  EXPECT_EQ(config.maps.ray_tracing, "every_ray");
  EXPECT_NE(ErrorOf(R"({"maps": {"ray_tracing": "bundled"}})").find("maps.ray_tracing: expected one of every_ray, end_cell"),
            std::string::npos);
}

TEST(ServerConfigTest, OutOfRangeValuesAreErrorsNamingTheKey) {
  EXPECT_EQ(ErrorOf(R"({"grpc": {"port": 70000}})"),
            "grpc.port: expected integer in [0, 65535], got 70000");
  EXPECT_EQ(ErrorOf(R"({"http": {"port": -1}})"),
            "http.port: expected integer in [0, 65535], got -1");
  EXPECT_EQ(ErrorOf(R"({"grpc": {"port": 18446744073709551615}})"),
            "grpc.port: expected integer in [0, 65535], got 18446744073709551615");
  EXPECT_EQ(ErrorOf(R"({"grpc": {"port": 65535}})"), "");
  EXPECT_NE(ErrorOf(R"({"pipeline": {"workers": -2}})").find("pipeline.workers: expected integer"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"pipeline": {"workers": 0}})").find("pipeline.workers"), std::string::npos);
  EXPECT_NE(ErrorOf(R"({"pipeline": {"inference_threads": 0}})").find("pipeline.inference_threads"),
            std::string::npos);
  EXPECT_EQ(ErrorOf(R"({"pipeline": {"estimate_workers": -1}})"),
            "pipeline.estimate_workers: expected integer in [0, 256], got -1");
  EXPECT_NE(ErrorOf(R"({"grpc": {"shutdown_grace_s": -0.5}})").find("grpc.shutdown_grace_s"),
            std::string::npos);
  EXPECT_NE(
      ErrorOf(R"({"limits": {"max_points_per_frame": 0}})").find("limits.max_points_per_frame"),
      std::string::npos);
}

TEST(ServerConfigTest, WrongTypesAreErrorsNamingTheKey) {
  EXPECT_EQ(ErrorOf(R"({"grpc": {"port": "50051"}})"),
            "grpc.port: expected integer in [0, 65535], got \"50051\"");
  EXPECT_NE(ErrorOf(R"({"grpc": {"port": 50051.5}})").find("grpc.port: expected integer"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"grpc": {"port": true}})").find("grpc.port: expected integer"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"grpc": {"port": null}})").find("grpc.port: expected integer"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"data_dir": 5})").find("data_dir: expected non-empty string"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"data_dir": ""})").find("data_dir: expected non-empty string"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"grpc": {"shutdown_grace_s": "5"}})")
                .find("grpc.shutdown_grace_s: expected number"),
            std::string::npos);
  EXPECT_EQ(ErrorOf(R"({"log": {"level": "loud"}})"),
            "log.level: expected one of trace, debug, info, warn, error, critical, off, got "
            "\"loud\"");
  EXPECT_EQ(ErrorOf(R"({"grpc": 50051})"), "grpc: expected object, got 50051");
  EXPECT_EQ(ErrorOf(R"([1, 2])"), "(top level): expected object, got [1,2]");
}

TEST(ServerConfigTest, DuplicateKeysAreErrors) {
  EXPECT_EQ(ErrorOf(R"({"grpc": {"port": 1, "port": 2}})"), "grpc.port: duplicate key");
  EXPECT_EQ(ErrorOf(R"({"log": {}, "log": {}})"), "log: duplicate key");
  // The same name in different sections is fine.
  EXPECT_EQ(ErrorOf(R"({"grpc": {"port": 1}, "http": {"port": 2}})"), "");
}

TEST(ServerConfigTest, MalformedJsonIsAnError) {
  EXPECT_NE(ErrorOf(R"({"grpc": {"port": 1,}})").find("invalid JSON"), std::string::npos);
  EXPECT_NE(ErrorOf("").find("invalid JSON"), std::string::npos);
}

TEST(ServerConfigTest, RelationsBetweenKeysAreChecked) {
  ServerConfig config;
  config.grpc.port = 9000;
  config.http.port = 9000;
  Status status = ValidateServerConfig(config);
  EXPECT_EQ(status.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("http.port: must differ from grpc.port"), std::string::npos);
  config.grpc.port = 0;
  config.http.port = 0;  // two free ports: fine
  EXPECT_TRUE(ValidateServerConfig(config).ok());

  config.grpc.max_message_bytes = 1 << 20;  // 1 MiB cannot carry 500000 points
  status = ValidateServerConfig(config);
  EXPECT_NE(status.message().find("grpc.max_message_bytes"), std::string::npos) << status.message();
}

TEST(ServerConfigTest, ValidateCatchesBadFieldsOfConfigsBuiltInCode) {
  ServerConfig config;
  config.pipeline.workers = -1;
  const Status status = ValidateServerConfig(config);
  EXPECT_EQ(status.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("pipeline.workers"), std::string::npos);
}

TEST(ServerConfigTest, OverridesApplyAfterTheFileAndAreValidated) {
  testdata::TempDir temp;
  const std::string path = temp.File("config.json");
  ASSERT_TRUE(testdata::WriteFile(path, R"({"grpc": {"port": 1000}, "data_dir": "/a"})").ok());
  ConfigOverrides overrides;
  overrides.grpc_port = 2000;
  overrides.log_level = "warn";
  auto config = LoadServerConfig(path, overrides);
  ASSERT_TRUE(config.ok()) << config.status().ToString();
  EXPECT_EQ(config->grpc.port, 2000);
  EXPECT_EQ(config->data_dir, "/a");
  EXPECT_EQ(config->log.level, LogLevel::kWarn);

  overrides.grpc_port = 70000;
  config = LoadServerConfig(path, overrides);
  ASSERT_FALSE(config.ok());
  EXPECT_EQ(config.status().message(),
            "command line: grpc.port: expected integer in [0, 65535], got 70000");

  ConfigOverrides bad_level;
  bad_level.log_level = "verbose";
  config = LoadServerConfig(std::nullopt, bad_level);
  ASSERT_FALSE(config.ok());
  EXPECT_NE(config.status().message().find("log.level"), std::string::npos);
}

TEST(ServerConfigTest, FileErrorsNameTheFile) {
  testdata::TempDir temp;
  auto missing = LoadServerConfig(temp.File("absent.json"), {});
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("absent.json"), std::string::npos);

  const std::string path = temp.File("bad.json");
  ASSERT_TRUE(testdata::WriteFile(path, R"({"http": {"threads": 0}})").ok());
  auto bad = LoadServerConfig(path, {});
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(bad.status().message().rfind("config " + path + ": http.threads:", 0), 0u)
      << bad.status().message();
}

TEST(ServerConfigTest, JsonRoundTrips) {
  ServerConfig config;
  config.data_dir = "/x";
  config.grpc.shutdown_grace_s = 0.25;
  config.log.level = LogLevel::kOff;
  ServerConfig copy;
  ASSERT_TRUE(ApplyConfigJson(ServerConfigToJson(config, 2), &copy).ok());
  EXPECT_EQ(ServerConfigToJson(copy), ServerConfigToJson(config));
}

TEST(ServerConfigTest, TheExampleConfigHasEveryKeyAtItsDefault) {
  auto text = testdata::ReadFile(MAPSERVER_SOURCE_DIR "/deploy/mapserver.example.json");
  ASSERT_TRUE(text.ok()) << text.status().ToString();
  const json example = json::parse(*text, nullptr, /*allow_exceptions=*/false,
                                   /*ignore_comments=*/true);
  ASSERT_FALSE(example.is_discarded());
  std::vector<std::string> example_keys;
  CollectLeafKeys(example, "", &example_keys);
  std::vector<std::string> schema_keys = ServerConfigKeys();
  std::sort(example_keys.begin(), example_keys.end());
  std::sort(schema_keys.begin(), schema_keys.end());
  EXPECT_EQ(example_keys, schema_keys);

  ServerConfig config;
  ASSERT_TRUE(ApplyConfigJson(*text, &config).ok());
  EXPECT_EQ(ServerConfigToJson(config), ServerConfigToJson(ServerConfig{}));
}

}  // namespace
}  // namespace mapserver

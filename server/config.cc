#include "server/config.h"

#include "storage/wal_recovery.h"

#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <utility>

#include <unistd.h>

#include "server/core/mapping/map_config.h"
#include "server/strict_json.h"

namespace mapserver {
namespace {

using json = nlohmann::json;

constexpr std::array<std::pair<LogLevel, std::string_view>, 7> kLogLevelNames = {{
    {LogLevel::kTrace, "trace"},
    {LogLevel::kDebug, "debug"},
    {LogLevel::kInfo, "info"},
    {LogLevel::kWarn, "warn"},
    {LogLevel::kError, "error"},
    {LogLevel::kCritical, "critical"},
    {LogLevel::kOff, "off"},
}};

// Shorter tokens are too easy to guess.
constexpr size_t kMinTokenChars = 16;

// The schema: one entry per key, bound to the field of a ServerConfig it reads and writes.
// Parsing, validation, dumping and the key list all walk this one table, so they cannot drift.
struct Field {
  std::string name;
  // A section (an object of further keys) when non-empty.
  std::vector<Field> children;
  // For leaves: checks type and range of `value` and stores it; `key` is the full path.
  std::function<Status(const json& value, const std::string& key)> set;
  std::function<json()> get;
};

// A value for an error message: JSON text, shortened.
std::string Describe(const json& value) {
  std::string text = value.dump();
  constexpr size_t kMaxChars = 60;
  if (text.size() > kMaxChars) text = text.substr(0, kMaxChars) + "...";
  return text;
}

Status KeyError(const std::string& key, const std::string& message) {
  return InvalidArgumentError((key.empty() ? std::string("(top level)") : key) + ": " + message);
}

template <typename Int>
Field IntField(std::string name, Int* target, int64_t min, int64_t max) {
  Field field;
  field.name = std::move(name);
  field.set = [target, min, max](const json& value, const std::string& key) -> Status {
    bool in_range = false;
    int64_t v = 0;
    if (value.is_number_unsigned()) {
      const auto u = value.get<uint64_t>();
      v = static_cast<int64_t>(u);
      in_range = u <= static_cast<uint64_t>(max) && v >= min;
    } else if (value.is_number_integer()) {
      v = value.get<int64_t>();
      in_range = v >= min && v <= max;
    }
    if (!in_range) {
      return KeyError(key, "expected integer in [" + std::to_string(min) + ", " +
                               std::to_string(max) + "], got " + Describe(value));
    }
    *target = static_cast<Int>(v);
    return Status::Ok();
  };
  field.get = [target] { return json(*target); };
  return field;
}

Field DoubleField(std::string name, double* target, double min, double max) {
  Field field;
  field.name = std::move(name);
  field.set = [target, min, max](const json& value, const std::string& key) -> Status {
    if (!value.is_number() || !std::isfinite(value.get<double>()) || value.get<double>() < min ||
        value.get<double>() > max) {
      return KeyError(key, "expected number in [" + json(min).dump() + ", " + json(max).dump() +
                               "], got " + Describe(value));
    }
    *target = value.get<double>();
    return Status::Ok();
  };
  field.get = [target] { return json(*target); };
  return field;
}

Field NonEmptyStringField(std::string name, std::string* target) {
  Field field;
  field.name = std::move(name);
  field.set = [target](const json& value, const std::string& key) -> Status {
    if (!value.is_string() || value.get_ref<const std::string&>().empty()) {
      return KeyError(key, "expected non-empty string, got " + Describe(value));
    }
    *target = value.get<std::string>();
    return Status::Ok();
  };
  field.get = [target] { return json(*target); };
  return field;
}

// A string that may be empty (e.g. "use the default").
Field StringField(std::string name, std::string* target) {
  Field field;
  field.name = std::move(name);
  field.set = [target](const json& value, const std::string& key) -> Status {
    if (!value.is_string()) return KeyError(key, "expected string, got " + Describe(value));
    *target = value.get<std::string>();
    return Status::Ok();
  };
  field.get = [target] { return json(*target); };
  return field;
}

// One of `allowed`.
Field ChoiceField(std::string name, std::string* target, std::vector<std::string> allowed) {
  Field field;
  field.name = std::move(name);
  field.set = [target, allowed](const json& value, const std::string& key) -> Status {
    if (value.is_string()) {
      for (const std::string& a : allowed) {
        if (value.get_ref<const std::string&>() == a) {
          *target = a;
          return Status::Ok();
        }
      }
    }
    std::string names;
    for (const std::string& a : allowed) names += (names.empty() ? "" : ", ") + a;
    return KeyError(key, "expected one of " + names + ", got " + Describe(value));
  };
  field.get = [target] { return json(*target); };
  return field;
}

Field LogLevelField(std::string name, LogLevel* target) {
  Field field;
  field.name = std::move(name);
  field.set = [target](const json& value, const std::string& key) -> Status {
    if (value.is_string()) {
      for (const auto& [level, level_name] : kLogLevelNames) {
        if (value.get_ref<const std::string&>() == level_name) {
          *target = level;
          return Status::Ok();
        }
      }
    }
    std::string names;
    for (const auto& entry : kLogLevelNames) {
      names += (names.empty() ? "" : ", ") + std::string(entry.second);
    }
    return KeyError(key, "expected one of " + names + ", got " + Describe(value));
  };
  field.get = [target] { return json(std::string(LogLevelName(*target))); };
  return field;
}

Field BoolField(std::string name, bool* target) {
  Field field;
  field.name = std::move(name);
  field.set = [target](const json& value, const std::string& key) -> Status {
    if (!value.is_boolean()) return KeyError(key, "expected true or false, got " + Describe(value));
    *target = value.get<bool>();
    return Status::Ok();
  };
  field.get = [target] { return json(*target); };
  return field;
}

// An array of non-empty strings of at least `min_chars` characters each.
Field StringListField(std::string name, std::vector<std::string>* target, size_t min_chars) {
  Field field;
  field.name = std::move(name);
  field.set = [target, min_chars](const json& value, const std::string& key) -> Status {
    if (!value.is_array()) return KeyError(key, "expected array of strings, got " + Describe(value));
    std::vector<std::string> out;
    for (size_t i = 0; i < value.size(); ++i) {
      const json& item = value[i];
      if (!item.is_string() || item.get_ref<const std::string&>().size() < min_chars) {
        return KeyError(key + "[" + std::to_string(i) + "]",
                        "expected string of at least " + std::to_string(min_chars) +
                            " characters, got " + Describe(item));
      }
      out.push_back(item.get<std::string>());
    }
    *target = std::move(out);
    return Status::Ok();
  };
  field.get = [target] { return json(*target); };
  return field;
}

// "" or a string of at least `min_chars` characters.
Field OptionalSecretField(std::string name, std::string* target, size_t min_chars) {
  Field field;
  field.name = std::move(name);
  field.set = [target, min_chars](const json& value, const std::string& key) -> Status {
    if (!value.is_string() ||
        (!value.get_ref<const std::string&>().empty() && value.get_ref<const std::string&>().size() < min_chars)) {
      return KeyError(key, "expected \"\" or a string of at least " + std::to_string(min_chars) +
                               " characters");  // never echo a secret
    }
    *target = value.get<std::string>();
    return Status::Ok();
  };
  field.get = [target] { return json(*target); };
  return field;
}

Field Section(std::string name, std::vector<Field> children) {
  Field field;
  field.name = std::move(name);
  field.children = std::move(children);
  return field;
}

std::vector<Field> Schema(ServerConfig* c) {
  return {
      NonEmptyStringField("data_dir", &c->data_dir),
      Section("grpc",
              {
                  NonEmptyStringField("listen_address", &c->grpc.listen_address),
                  IntField("port", &c->grpc.port, 0, 65535),
                  // 4 KiB: below that not even a health check fits comfortably.
                  IntField("max_message_bytes", &c->grpc.max_message_bytes, 4096,
                           std::numeric_limits<int32_t>::max()),
                  DoubleField("shutdown_grace_s", &c->grpc.shutdown_grace_s, 0.0, 600.0),
              }),
      Section("http",
              {
                  NonEmptyStringField("listen_address", &c->http.listen_address),
                  IntField("port", &c->http.port, 0, 65535),
                  IntField("threads", &c->http.threads, 1, 256),
                  IntField("io_threads", &c->http.io_threads, 1, 64),
                  IntField("max_queued_requests", &c->http.max_queued_requests, 1, 1000000),
                  DoubleField("header_timeout_s", &c->http.header_timeout_s, 0.1, 3600.0),
                  DoubleField("body_timeout_s", &c->http.body_timeout_s, 0.1, 3600.0),
                  DoubleField("keep_alive_timeout_s", &c->http.keep_alive_timeout_s, 0.1, 3600.0),
                  DoubleField("write_timeout_s", &c->http.write_timeout_s, 0.1, 3600.0),
                  IntField("max_header_bytes", &c->http.max_header_bytes, 1024, 1 << 20),
                  IntField("max_body_bytes", &c->http.max_body_bytes, 1024, 1 << 30),
                  IntField("max_connections", &c->http.max_connections, 1, 1000000),
                  IntField("max_connections_per_address", &c->http.max_connections_per_address, 1, 1000000),
                  IntField("max_unauthenticated_connections", &c->http.max_unauthenticated_connections, 1, 1000000),
                  IntField("max_streams", &c->http.max_streams, 0, 1000000),
                  IntField("max_streams_per_token", &c->http.max_streams_per_token, 0, 1000000),
                  StringField("web_dir", &c->http.web_dir),
              }),
      Section("log", {LogLevelField("level", &c->log.level)}),
      Section("pipeline", {IntField("workers", &c->pipeline.workers, 1, 256),
                           IntField("estimate_workers", &c->pipeline.estimate_workers, 0, 256),
                           IntField("inference_threads", &c->pipeline.inference_threads, 1, 256),
                           IntField("nice", &c->pipeline.nice, 0, 19)}),
      Section("limits",
              {
                  IntField("max_points_per_frame", &c->limits.max_points_per_frame, 1, 10000000),
                  DoubleField("max_frames_per_s", &c->limits.max_frames_per_s, 0.1, 10000.0),
                  IntField("max_region_cells", &c->limits.max_region_cells, 1, 1 << 26),
                  IntField("max_costmap_cells", &c->limits.max_costmap_cells, 1, 1 << 28),
              }),
      Section("storage",
              {ChoiceField("engine", &c->storage.engine, {"rocksdb", "jetstream"}),
               StringField("jetstream_url", &c->storage.jetstream_url),
               IntField("jetstream_replicas", &c->storage.jetstream_replicas, 1, 5),
               IntField("jetstream_max_log_bytes", &c->storage.jetstream_max_log_bytes, int64_t{1} << 20, int64_t{1} << 50),
               DoubleField("jetstream_lease_ttl_s", &c->storage.jetstream_lease_ttl_s, 1.0, 600.0),
               DoubleField("cluster_refresh_interval_s", &c->storage.cluster_refresh_interval_s, 0.1, 86400.0),
               StringField("node_id", &c->storage.node_id),
               DoubleField("flush_interval_s", &c->storage.flush_interval_s, 0.01, 3600.0),
               ChoiceField("wal_recovery", &c->storage.wal_recovery, storage::WalRecoveryNames()),
               ChoiceField("on_lost_frames", &c->storage.on_lost_frames, {"report", "refuse"})}),
      Section("maps", {ChoiceField("ray_tracing", &c->maps.ray_tracing, mapping::RayTracingNames()),
                       IntField("memory_budget_bytes", &c->maps.memory_budget_bytes, 0, int64_t{1} << 50)}),
      Section("routes", {DoubleField("max_snap_distance_m", &c->routes.max_snap_distance_m, 0.0, 1e7)}),
      Section("localization", {StringField("road_model", &c->localization.road_model),
                               BoolField("scan_to_map", &c->localization.scan_to_map),
                               BoolField("sweep_compensation", &c->localization.sweep_compensation),
                               DoubleField("sweep_period_s", &c->localization.sweep_period_s, 0.001, 10.0)}),
      Section("auth",
              {
                  BoolField("enabled", &c->auth.enabled),
                  OptionalSecretField("admin_token", &c->auth.admin_token, kMinTokenChars),
                  StringListField("viewer_tokens", &c->auth.viewer_tokens, kMinTokenChars),
                  BoolField("robot_tokens_read_all_maps", &c->auth.robot_tokens_read_all_maps),
              }),
      Section("tls",
              {
                  StringField("cert_file", &c->tls.cert_file),
                  StringField("key_file", &c->tls.key_file),
              }),
      Section("dynamics",
              {
                  ChoiceField("estimator", &c->dynamics.estimator, dynamics::DynamicsEstimatorNames()),
                  StringField("model_dir", &c->dynamics.model_dir),
                  BoolField("cnn_output_block_in_cpp", &c->dynamics.cnn_output_block_in_cpp),
                  BoolField("map_evidence", &c->dynamics.map_evidence),
                  StringField("map_evidence_model", &c->dynamics.map_evidence_model),
                  // The sensor's range image (issue 19, other LiDARs): rows = beams, evenly over
                  // the vertical field of view. The forests and diffseq project with it; the CNN
                  // projects with the geometry it was trained on (its model's json).
                  Section("range_image",
                          {
                              IntField("height", &c->dynamics.image.height, 1, 4096),
                              IntField("width", &c->dynamics.image.width, 8, 65536),
                              DoubleField("fov_up_deg", &c->dynamics.image.fov_up_deg, -90.0, 90.0),
                              DoubleField("fov_down_deg", &c->dynamics.image.fov_down_deg, -90.0, 90.0),
                              ChoiceField("rows", &c->dynamics.image.rows,
                                          {dynamics::kRowsFromElevation, dynamics::kRowsFromRingTopFirst,
                                           dynamics::kRowsFromRingBottomFirst}),
                          }),
                  Section("motion_prior",
                          {
                              DoubleField("keyframe_distance_m", &c->dynamics.motion.keyframe_distance_m, 0.01, 1000.0),
                              DoubleField("keyframe_interval_s", &c->dynamics.motion.keyframe_interval_s, 0.01, 3600.0),
                              IntField("max_keyframes", &c->dynamics.motion.max_keyframes, 0, 16),
                          }),
              }),
  };
}

// Applies the object `value` (at key path `path`, "" for the top level) through `fields`.
Status ApplyObject(const json& value, const std::string& path, const std::vector<Field>& fields) {
  if (!value.is_object()) return KeyError(path, "expected object, got " + Describe(value));
  for (auto it = value.begin(); it != value.end(); ++it) {
    const std::string key = path.empty() ? it.key() : path + "." + it.key();
    const Field* field = nullptr;
    for (const Field& candidate : fields) {
      if (candidate.name == it.key()) field = &candidate;
    }
    if (field == nullptr) {
      std::string known;
      for (const Field& candidate : fields) known += (known.empty() ? "" : ", ") + candidate.name;
      return KeyError(key, "unknown key (known here: " + known + ")");
    }
    if (!field->children.empty()) {
      MAPSERVER_RETURN_IF_ERROR(ApplyObject(it.value(), key, field->children));
    } else {
      MAPSERVER_RETURN_IF_ERROR(field->set(it.value(), key));
    }
  }
  return Status::Ok();
}

json ToJson(const std::vector<Field>& fields) {
  json object = json::object();
  for (const Field& field : fields) {
    object[field.name] = field.children.empty() ? field.get() : ToJson(field.children);
  }
  return object;
}

void CollectKeys(const std::vector<Field>& fields, const std::string& prefix,
                 std::vector<std::string>* keys) {
  for (const Field& field : fields) {
    if (field.children.empty()) {
      keys->push_back(prefix + field.name);
    } else {
      CollectKeys(field.children, prefix + field.name + ".", keys);
    }
  }
}

}  // namespace

std::string_view LogLevelName(LogLevel level) {
  for (const auto& [candidate, name] : kLogLevelNames) {
    if (candidate == level) return name;
  }
  return "unknown";
}

Status ApplyConfigJson(std::string_view json_text, ServerConfig* config) {
  StatusOr<json> document = ParseJsonRefusingDuplicateKeys(json_text, /*ignore_comments=*/true);
  if (!document.ok()) return document.status();
  return ApplyObject(*document, "", Schema(config));
}

Status ApplyConfigOverrides(const ConfigOverrides& overrides, ServerConfig* config) {
  // Overrides go through the same schema as the file, so they are validated the same way.
  json document = json::object();
  if (overrides.data_dir) document["data_dir"] = *overrides.data_dir;
  if (overrides.grpc_port) document["grpc"]["port"] = *overrides.grpc_port;
  if (overrides.http_port) document["http"]["port"] = *overrides.http_port;
  if (overrides.log_level) document["log"]["level"] = *overrides.log_level;
  const Status status = ApplyObject(document, "", Schema(config));
  if (!status.ok()) return InvalidArgumentError("command line: " + status.message());
  return Status::Ok();
}

Status ValidateServerConfig(const ServerConfig& config) {
  // Every per-field check: re-apply the config's own values through the schema.
  ServerConfig copy = config;
  ServerConfig scratch;
  MAPSERVER_RETURN_IF_ERROR(ApplyObject(ToJson(Schema(&copy)), "", Schema(&scratch)));
  if (config.grpc.port != 0 && config.grpc.port == config.http.port) {
    return KeyError("http.port", "must differ from grpc.port (both are " +
                                     std::to_string(config.http.port) + ")");
  }
  // One ScanFrame of the largest allowed size must fit into a gRPC message (16 bytes per point,
  // 2 per ring index, plus a little for the other fields).
  const int64_t frame_bytes = int64_t{18} * config.limits.max_points_per_frame + 4096;
  if (frame_bytes > config.grpc.max_message_bytes) {
    return KeyError("grpc.max_message_bytes",
                    "must be at least " + std::to_string(frame_bytes) +
                        " to carry a frame of limits.max_points_per_frame = " +
                        std::to_string(config.limits.max_points_per_frame) + " points, got " +
                        std::to_string(config.grpc.max_message_bytes));
  }
  if (!(config.dynamics.image.fov_up_deg > config.dynamics.image.fov_down_deg)) {
    return KeyError("dynamics.range_image.fov_up_deg", "must be above dynamics.range_image.fov_down_deg");
  }
  if (config.tls.cert_file.empty() != config.tls.key_file.empty()) {
    return KeyError(config.tls.cert_file.empty() ? "tls.cert_file" : "tls.key_file",
                    "tls.cert_file and tls.key_file must be given together");
  }
  return Status::Ok();
}

StatusOr<ServerConfig> LoadServerConfig(const std::optional<std::string>& path,
                                        const ConfigOverrides& overrides) {
  ServerConfig config;
  if (path) {
    std::ifstream file(*path, std::ios::binary);
    if (!file) {
      return NotFoundError("config " + *path + ": cannot open: " + std::strerror(errno));
    }
    std::ostringstream text;
    text << file.rdbuf();
    if (file.bad()) {
      return NotFoundError("config " + *path + ": cannot read: " + std::strerror(errno));
    }
    const Status status = ApplyConfigJson(text.str(), &config);
    if (!status.ok()) return InvalidArgumentError("config " + *path + ": " + status.message());
  }
  MAPSERVER_RETURN_IF_ERROR(ApplyConfigOverrides(overrides, &config));
  MAPSERVER_RETURN_IF_ERROR(ValidateServerConfig(config));
  return config;
}

std::string ServerConfigToJson(const ServerConfig& config, int indent) {
  ServerConfig copy = config;
  return ToJson(Schema(&copy)).dump(indent);
}

std::vector<std::string> ServerConfigKeys() {
  ServerConfig scratch;
  std::vector<std::string> keys;
  CollectKeys(Schema(&scratch), "", &keys);
  return keys;
}

size_t MemoryBudgetBytes(int64_t configured) {
  if (configured > 0) return static_cast<size_t>(configured);
  const long pages = sysconf(_SC_PHYS_PAGES), page_bytes = sysconf(_SC_PAGE_SIZE);
  uint64_t memory = pages > 0 && page_bytes > 0 ? static_cast<uint64_t>(pages) * static_cast<uint64_t>(page_bytes)
                                                : uint64_t{1} << 32;
  // A container's limit ("max" when none).
  std::ifstream cgroup("/sys/fs/cgroup/memory.max");
  uint64_t limit = 0;
  if (cgroup >> limit && limit > 0) memory = std::min(memory, limit);
  return static_cast<size_t>(memory / 2);
}

}  // namespace mapserver

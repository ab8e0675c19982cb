#include "server/api/http_json.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <string_view>
#include <vector>

namespace mapserver::api {

std::string Base64Of(std::string_view bytes) {
  static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 3 <= bytes.size(); i += 3) {
    const uint32_t v = (static_cast<uint32_t>(static_cast<unsigned char>(bytes[i])) << 16) |
                       (static_cast<uint32_t>(static_cast<unsigned char>(bytes[i + 1])) << 8) |
                       static_cast<uint32_t>(static_cast<unsigned char>(bytes[i + 2]));
    for (int shift = 18; shift >= 0; shift -= 6) out.push_back(kAlphabet[(v >> shift) & 63u]);
  }
  const size_t rest = bytes.size() - i;
  if (rest > 0) {
    uint32_t v = static_cast<uint32_t>(static_cast<unsigned char>(bytes[i])) << 16;
    if (rest == 2) v |= static_cast<uint32_t>(static_cast<unsigned char>(bytes[i + 1])) << 8;
    out.push_back(kAlphabet[(v >> 18) & 63u]);
    out.push_back(kAlphabet[(v >> 12) & 63u]);
    out.push_back(rest == 2 ? kAlphabet[(v >> 6) & 63u] : '=');
    out.push_back('=');
  }
  return out;
}

using nlohmann::json;

int HttpStatusOf(StatusCode code) {
  switch (code) {
    case StatusCode::kOk: return 200;
    case StatusCode::kCancelled: return 499;  // the client closed the request
    case StatusCode::kInvalidArgument: return 400;
    case StatusCode::kFailedPrecondition: return 400;
    case StatusCode::kNotFound: return 404;
    case StatusCode::kUnauthenticated: return 401;
    case StatusCode::kPermissionDenied: return 403;
    case StatusCode::kAlreadyExists: return 409;
    case StatusCode::kAborted: return 409;
    case StatusCode::kResourceExhausted: return 429;
    case StatusCode::kOutOfRange: return 416;
    case StatusCode::kUnimplemented: return 501;
    case StatusCode::kUnavailable: return 503;
    case StatusCode::kDeadlineExceeded: return 504;
    default: return 500;
  }
}

std::string JsonText(const json& value) { return value.dump(-1, ' ', false, json::error_handler_t::replace); }

http::Response JsonResponse(const json& body, int status) {
  http::Response response;
  response.status = status;
  response.content_type = kJsonType;
  response.body = JsonText(body);
  return response;
}

std::string ErrorJsonText(const Status& status) {
  return JsonText({{"error", {{"code", StatusCodeName(status.code())}, {"message", status.message()}}}});
}

http::Response ErrorResponse(const Status& status) {
  http::Response response;
  response.status = HttpStatusOf(status.code());
  response.content_type = kJsonType;
  response.body = ErrorJsonText(status);
  if (status.code() == StatusCode::kUnauthenticated) response.SetHeader("WWW-Authenticate", "Bearer");
  return response;
}

json ToJson(const v1::MapInfo& info) {
  json out = {
      {"map_id", info.map_id()},
      {"has_origin", info.has_origin()},
      {"origin", nullptr},
      {"voxel_size_m", info.voxel_size_m()},
      {"max_range_m", info.max_range_m()},
      {"block_size_cells", info.block_size_cells()},
      {"has_road_network", info.has_road_network()},
      {"map_version", info.map_version()},
      {"created_timestamp_s", info.created_timestamp_s()},
      {"ray_tracing", info.ray_tracing()},
      {"road_layer", info.road_layer()},
  };
  if (info.has_origin()) {
    out["origin"] = {{"lat_deg", info.origin().lat_deg()}, {"lon_deg", info.origin().lon_deg()},
                     {"alt_m", info.origin().alt_m()}};
  }
  return out;
}

json ToJson(const PackedCell& cell) {
  // Floats widen exactly to double; a reader that narrows back gets the same float.
  return {
      {"center_m", {static_cast<double>(cell.center_x_m), static_cast<double>(cell.center_y_m),
                    static_cast<double>(cell.center_z_m)}},
      {"reflectance", static_cast<double>(cell.reflectance)},
      {"p_static", static_cast<double>(cell.p_static)},
      {"p_movable", static_cast<double>(cell.p_movable)},
      {"p_moving", static_cast<double>(cell.p_moving)},
      {"last_break_scan", cell.last_break_scan},
  };
}

namespace {

// A float as JSON at `at`: the shortest text that reads back as that float (std::to_chars of
// the float), so a reader that narrows the number gets the float exactly. About half the bytes
// and 0.6 of the time of the shortest text of the float widened to double ("0.1" instead of
// "0.10000000149011612"), which is what a JSON tree of the widened value writes. Non-finite
// values (never in a map) become null, as in nlohmann::json. Returns the end.
char* PutNumber(float value, char* at, char* end) {
  if (!std::isfinite(value)) return std::copy_n("null", 4, at);
  return std::to_chars(at, end, value).ptr;
}

char* PutText(std::string_view text, char* at) { return std::copy(text.begin(), text.end(), at); }

}  // namespace

void AppendCellJson(const PackedCell& cell, std::string* out) {
  // Keys in nlohmann::json's (sorted) order. Written into one buffer and appended once: a
  // region answer is tens of thousands of cells. 7 floats of at most 15 characters, a uint32 of
  // at most 10 and 86 characters of keys and punctuation fit.
  char text[256];
  char* const end = text + sizeof(text);
  char* at = PutText("{\"center_m\":[", text);
  at = PutNumber(cell.center_x_m, at, end);
  *at++ = ',';
  at = PutNumber(cell.center_y_m, at, end);
  *at++ = ',';
  at = PutNumber(cell.center_z_m, at, end);
  at = PutText("],\"last_break_scan\":", at);
  at = std::to_chars(at, end, cell.last_break_scan).ptr;
  at = PutText(",\"p_movable\":", at);
  at = PutNumber(cell.p_movable, at, end);
  at = PutText(",\"p_moving\":", at);
  at = PutNumber(cell.p_moving, at, end);
  at = PutText(",\"p_static\":", at);
  at = PutNumber(cell.p_static, at, end);
  at = PutText(",\"reflectance\":", at);
  at = PutNumber(cell.reflectance, at, end);
  *at++ = '}';
  out->append(text, at);
}

StatusOr<json> CellsToJson(const v1::PackedCells& packed) {
  auto cells = DecodePackedCells(packed.data(), packed.count());
  if (!cells.ok()) return cells.status();
  json out = json::array();
  for (const PackedCell& cell : *cells) out.push_back(ToJson(cell));
  return out;
}

json ToJson(const v1::Transform& t) {
  return {
      {"translation_m", {t.translation_m().x(), t.translation_m().y(), t.translation_m().z()}},
      {"rotation_wxyz", {t.rotation().w(), t.rotation().x(), t.rotation().y(), t.rotation().z()}},
  };
}

namespace {

// Heading (rotation about z) of a transform message [rad].
double YawOf(const v1::Transform& t) {
  const auto& q = t.rotation();
  return std::atan2(2.0 * (q.w() * q.z() + q.x() * q.y()), 1.0 - 2.0 * (q.y() * q.y() + q.z() * q.z()));
}

}  // namespace

json ToJson(const v1::ProbabilitiesSourceRun& run) {
  return {{"source", run.source()}, {"first_seq", run.first_seq()}, {"last_seq", run.last_seq()}, {"frames", run.frames()}};
}

json ToJson(const v1::PoseEstimate& pose) {
  json out = {
      {"robot_id", pose.robot_id()},
      {"map_id", pose.map_id()},
      {"timestamp_s", pose.timestamp_s()},
      {"seq", pose.seq()},
      {"t_map_base", ToJson(pose.t_map_base())},
      {"t_map_sensor", ToJson(pose.t_map_sensor())},
      {"covariance_x_y_yaw",
       json(std::vector<double>(pose.covariance_x_y_yaw().begin(), pose.covariance_x_y_yaw().end()))},
      {"source", v1::PoseSource_Name(pose.source())},
      {"converged", pose.converged()},
      {"probabilities_source", pose.probabilities_source()},
      // Flat planar fields for viewers: the base's position and heading in the map frame.
      {"x", pose.t_map_base().translation_m().x()},
      {"y", pose.t_map_base().translation_m().y()},
      {"z", pose.t_map_base().translation_m().z()},
      {"yaw_rad", YawOf(pose.t_map_base())},
  };
  if (pose.has_base_geodetic()) {
    out["base_geodetic"] = {{"lat_deg", pose.base_geodetic().lat_deg()},
                            {"lon_deg", pose.base_geodetic().lon_deg()},
                            {"alt_m", pose.base_geodetic().alt_m()}};
  }
  return out;
}

std::string SseEvent(const char* event, const std::string& data, std::optional<uint64_t> id) {
  std::string out = std::string("event: ") + event + "\n";
  if (id) out += "id: " + std::to_string(*id) + "\n";
  return out + "data: " + data + "\n\n";
}

}  // namespace mapserver::api

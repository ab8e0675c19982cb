#include "server/api/http_params.h"

#include <charconv>
#include <cmath>
#include <limits>

#include "server/core/mapping/region_pages.h"

namespace mapserver::api {
namespace {

std::vector<std::string> SplitCommas(const std::string& text) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {
    const size_t comma = text.find(',', start);
    parts.push_back(text.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
    if (comma == std::string::npos) return parts;
    start = comma + 1;
  }
}

StatusOr<v1::DynamicType> ParseType(const std::string& field, const std::string& text) {
  if (text == "static") return v1::DYNAMIC_TYPE_STATIC;
  if (text == "movable") return v1::DYNAMIC_TYPE_MOVABLE;
  if (text == "moving") return v1::DYNAMIC_TYPE_MOVING;
  return InvalidArgumentError(field + ": must be static, movable or moving, got \"" + text + "\"");
}

Status ParsePageToken(const http::QueryParams& params, std::string* token) {
  const std::optional<std::string> text = params.Get("page_token");
  if (!text) return Status::Ok();
  auto bytes = BytesOfHex("page_token", *text);
  if (!bytes.ok()) return bytes.status();
  *token = std::move(*bytes);
  return Status::Ok();
}

}  // namespace

Status CheckParams(const http::QueryParams& params, const std::set<std::string_view>& known) {
  for (const auto& [name, value] : params.entries()) {
    if (name == kAccessTokenParam) continue;  // checked by the auth wrapper
    if (known.count(name) == 0) {
      std::string names;
      for (std::string_view k : known) names += (names.empty() ? "" : ", ") + std::string(k);
      return InvalidArgumentError(name + ": unknown parameter (known: " + (names.empty() ? std::string("none") : names) +
                                  ")");
    }
    if (params.Count(name) > 1) return InvalidArgumentError(name + ": given more than once");
  }
  return Status::Ok();
}

std::optional<double> ParseDouble(std::string_view text) {
  double value = 0.0;
  const char* end = text.data() + text.size();
  const auto [ptr, error] = std::from_chars(text.data(), end, value);
  if (text.empty() || error != std::errc() || ptr != end || !std::isfinite(value)) return std::nullopt;
  return value;
}

std::optional<uint64_t> ParseUnsigned(std::string_view text) {
  uint64_t value = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, error] = std::from_chars(text.data(), end, value);
  if (text.empty() || error != std::errc() || ptr != end) return std::nullopt;
  return value;
}

StatusOr<std::vector<double>> ParseNumbers(const std::string& field, const std::string& text, size_t count,
                                           const std::string& layout) {
  const std::vector<std::string> parts = SplitCommas(text);
  if (parts.size() != count) {
    return InvalidArgumentError(field + ": expected " + std::to_string(count) + " comma-separated numbers " + layout +
                                ", got \"" + text + "\"");
  }
  std::vector<double> values;
  for (size_t i = 0; i < parts.size(); ++i) {
    const std::optional<double> value = ParseDouble(parts[i]);
    if (!value) {
      return InvalidArgumentError(field + "[" + std::to_string(i) + "]: not a finite number: \"" + parts[i] + "\"");
    }
    values.push_back(*value);
  }
  return values;
}

StatusOr<uint64_t> ParseUnsignedParam(const std::string& field, const std::string& text, uint64_t max) {
  const std::optional<uint64_t> value = ParseUnsigned(text);
  if (!value || *value > max) {
    return InvalidArgumentError(field + ": expected an integer in [0, " + std::to_string(max) + "], got \"" + text + "\"");
  }
  return *value;
}

StatusOr<bool> ParseBoolParam(const std::string& field, const std::string& text) {
  if (text == "true") return true;
  if (text == "false") return false;
  return InvalidArgumentError(field + ": expected true or false, got \"" + text + "\"");
}

StatusOr<v1::GetRegionRequest> RegionRequestOf(const http::QueryParams& params, const std::string& map_id) {
  MAPSERVER_RETURN_IF_ERROR(
      CheckParams(params, {"box", "lod", "min_reflectance", "types", "max_cells", "format", "page_token"}));
  v1::GetRegionRequest out;
  out.set_map_id(map_id);
  const std::optional<std::string> box = params.Get("box");
  if (!box) return InvalidArgumentError("box: required (minx,miny,minz,maxx,maxy,maxz in the map frame [m])");
  auto values = ParseNumbers("box", *box, 6, "minx,miny,minz,maxx,maxy,maxz");
  if (!values.ok()) return values.status();
  v1::Box3* b = out.mutable_box_map();
  b->mutable_min_m()->set_x((*values)[0]);
  b->mutable_min_m()->set_y((*values)[1]);
  b->mutable_min_m()->set_z((*values)[2]);
  b->mutable_max_m()->set_x((*values)[3]);
  b->mutable_max_m()->set_y((*values)[4]);
  b->mutable_max_m()->set_z((*values)[5]);
  if (const auto lod = params.Get("lod")) {
    auto value = ParseUnsignedParam("lod", *lod, mapping::kMaxRegionLod);
    if (!value.ok()) return value.status();
    out.set_lod(static_cast<uint32_t>(*value));
  }
  if (const auto min_reflectance = params.Get("min_reflectance")) {
    const std::optional<double> value = ParseDouble(*min_reflectance);
    if (!value || *value < 0.0 || *value > 1.0) {
      return InvalidArgumentError("min_reflectance: expected a number in [0, 1], got \"" + *min_reflectance + "\"");
    }
    out.mutable_filter()->set_min_reflectance(static_cast<float>(*value));
  }
  if (const auto types = params.Get("types")) {
    const std::vector<std::string> names = SplitCommas(*types);
    for (size_t i = 0; i < names.size(); ++i) {
      auto type = ParseType("types[" + std::to_string(i) + "]", names[i]);
      if (!type.ok()) return type.status();
      out.mutable_filter()->add_types(*type);
    }
  }
  if (const auto max_cells = params.Get("max_cells")) {
    auto value = ParseUnsignedParam("max_cells", *max_cells, std::numeric_limits<uint32_t>::max());
    if (!value.ok()) return value.status();
    out.set_max_cells(static_cast<uint32_t>(*value));
  }
  if (const auto format = params.Get("format"); format && *format != "json" && *format != "binary") {
    return InvalidArgumentError("format: must be json or binary, got \"" + *format + "\"");
  }
  MAPSERVER_RETURN_IF_ERROR(ParsePageToken(params, out.mutable_page_token()));
  return out;
}

StatusOr<v1::GetCostmapRequest> CostmapRequestOf(const http::QueryParams& params, const std::string& map_id) {
  MAPSERVER_RETURN_IF_ERROR(CheckParams(params, {"box", "z", "resolution", "page_token"}));
  v1::GetCostmapRequest out;
  out.set_map_id(map_id);
  const std::optional<std::string> box = params.Get("box");
  if (!box) return InvalidArgumentError("box: required (minx,miny,maxx,maxy in the map frame [m])");
  auto values = ParseNumbers("box", *box, 4, "minx,miny,maxx,maxy");
  if (!values.ok()) return values.status();
  out.mutable_box_map()->mutable_min_m()->set_x((*values)[0]);
  out.mutable_box_map()->mutable_min_m()->set_y((*values)[1]);
  out.mutable_box_map()->mutable_max_m()->set_x((*values)[2]);
  out.mutable_box_map()->mutable_max_m()->set_y((*values)[3]);
  const std::optional<std::string> z = params.Get("z");
  if (!z) return InvalidArgumentError("z: required (zmin,zmax in the map frame [m])");
  auto z_values = ParseNumbers("z", *z, 2, "zmin,zmax");
  if (!z_values.ok()) return z_values.status();
  out.set_z_min_m((*z_values)[0]);
  out.set_z_max_m((*z_values)[1]);
  if (const auto resolution = params.Get("resolution")) {
    const std::optional<double> value = ParseDouble(*resolution);
    if (!value || *value < 0.0) {
      return InvalidArgumentError("resolution: expected a number >= 0 [m], got \"" + *resolution + "\"");
    }
    out.set_resolution_m(*value);
  }
  MAPSERVER_RETURN_IF_ERROR(ParsePageToken(params, out.mutable_page_token()));
  return out;
}

std::string HexOf(std::string_view bytes) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  out.reserve(bytes.size() * 2);
  for (char c : bytes) {
    const auto b = static_cast<unsigned char>(c);
    out.push_back(kHex[b >> 4]);
    out.push_back(kHex[b & 0xfu]);
  }
  return out;
}

StatusOr<std::string> BytesOfHex(const std::string& field, std::string_view hex) {
  const auto nibble = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
  };
  if (hex.size() % 2 != 0) return InvalidArgumentError(field + ": expected lowercase hex digits in pairs");
  std::string out;
  out.reserve(hex.size() / 2);
  for (size_t i = 0; i < hex.size(); i += 2) {
    const int hi = nibble(hex[i]), lo = nibble(hex[i + 1]);
    if (hi < 0 || lo < 0) return InvalidArgumentError(field + ": expected lowercase hex digits in pairs");
    out.push_back(static_cast<char>(hi * 16 + lo));
  }
  return out;
}

}  // namespace mapserver::api

// Query parameters of the HTTP API to typed values and request protos: every function checks
// what it reads and answers INVALID_ARGUMENT naming the parameter, so no handler sees an
// unchecked value. Pure functions (no I/O), fuzzed by tests/fuzz.
// Thread-safety: free functions.
#pragma once

#include <cstdint>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "mapserver/v1/map.pb.h"
#include "common/status.h"
#include "server/http/http_types.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// The query parameter that carries a bearer token where headers cannot (EventSource).
inline constexpr char kAccessTokenParam[] = "access_token";

// INVALID_ARGUMENT naming the first parameter that is not in `known` (access_token aside), or
// one given twice.
Status CheckParams(const http::QueryParams& params, const std::set<std::string_view>& known);

// A finite number written in full (no trailing characters).
std::optional<double> ParseDouble(std::string_view text);
std::optional<uint64_t> ParseUnsigned(std::string_view text);
// `count` comma-separated finite numbers; INVALID_ARGUMENT naming `field` and `layout`.
StatusOr<std::vector<double>> ParseNumbers(const std::string& field, const std::string& text, size_t count,
                                           const std::string& layout);
// An integer in [0, max]; INVALID_ARGUMENT naming `field`.
StatusOr<uint64_t> ParseUnsignedParam(const std::string& field, const std::string& text, uint64_t max);
// "true" or "false".
StatusOr<bool> ParseBoolParam(const std::string& field, const std::string& text);

// GET .../region: box (required), lod, min_reflectance, types, max_cells, page_token, format.
StatusOr<v1::GetRegionRequest> RegionRequestOf(const http::QueryParams& params, const std::string& map_id);
// GET .../costmap: box and z (required), resolution, page_token.
StatusOr<v1::GetCostmapRequest> CostmapRequestOf(const http::QueryParams& params, const std::string& map_id);

// Page tokens travel in URLs as lowercase hex; INVALID_ARGUMENT naming `field` for anything else.
std::string HexOf(std::string_view bytes);
StatusOr<std::string> BytesOfHex(const std::string& field, std::string_view hex);

}  // namespace mapserver::api

// Fuzz target: an HTTP request target ("/api/v1/maps/m/region?box=...") -> ParseTarget (path
// and query, percent-decoding), the API's Router, then the region and costmap parameter
// parsers (RegionRequestOf, CostmapRequestOf) and the page-token hex codec.
//
// Properties beyond "no crash": every error is INVALID_ARGUMENT with a message; a matched
// route's {map_id} is one non-empty segment without '/' unless it was sent escaped; an accepted
// region or costmap request has finite coordinates, a level of detail <= kMaxRegionLod and a
// resolution >= 0; hex decoding inverts hex encoding for any bytes.
#include <cmath>
#include <string>

#include "server/api/http_params.h"
#include "server/core/mapping/region_pages.h"
#include "server/http/http_types.h"
#include "tests/fuzz/fuzz_check.h"

namespace {

using namespace mapserver;

const http::Router& ApiRouter() {
  static const http::Router* router = [] {
    auto* r = new http::Router();
    for (const char* pattern : {"/api/v1/maps/{map_id}/region", "/api/v1/maps/{map_id}/costmap",
                                "/api/v1/maps/{map_id}/robots/{robot_id}/token", "/api/v1/maps/{map_id}"}) {
      r->Add("GET", pattern, [](const http::Request&) { return http::Response{}; });
    }
    return r;
  }();
  return *router;
}

bool Finite(const v1::Vector3& v) { return std::isfinite(v.x()) && std::isfinite(v.y()) && std::isfinite(v.z()); }

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view input = fuzz::AsBytes(data, size);

  // The page-token codec on the raw bytes.
  const std::string hex = api::HexOf(input);
  auto back = api::BytesOfHex("page_token", hex);
  fuzz::Require(back.ok() && *back == input, "BytesOfHex(HexOf(x)) == x");
  auto decoded_input = api::BytesOfHex("page_token", input);
  if (!decoded_input.ok()) fuzz::RequireDocumentedError(decoded_input.status(), {StatusCode::kInvalidArgument}, "BytesOfHex");

  StatusOr<http::ParsedTarget> target = http::ParseTarget(input);
  if (!target.ok()) {
    fuzz::RequireDocumentedError(target.status(), {StatusCode::kInvalidArgument}, "ParseTarget");
    return 0;
  }
  const http::Router::Match match = ApiRouter().Find("GET", target->raw_path);
  for (const auto& [name, value] : match.path_params) {
    fuzz::Require(!value.empty(), "a path parameter is one non-empty segment");
  }

  StatusOr<v1::GetRegionRequest> region = api::RegionRequestOf(target->params, "m");
  if (!region.ok()) {
    fuzz::RequireDocumentedError(region.status(), {StatusCode::kInvalidArgument}, "RegionRequestOf");
  } else {
    fuzz::Require(Finite(region->box_map().min_m()) && Finite(region->box_map().max_m()), "region box is finite");
    fuzz::Require(region->lod() <= mapping::kMaxRegionLod, "lod <= kMaxRegionLod");
    const float min_reflectance = region->filter().min_reflectance();
    fuzz::Require(min_reflectance >= 0.0f && min_reflectance <= 1.0f, "min_reflectance in [0, 1]");
  }

  StatusOr<v1::GetCostmapRequest> costmap = api::CostmapRequestOf(target->params, "m");
  if (!costmap.ok()) {
    fuzz::RequireDocumentedError(costmap.status(), {StatusCode::kInvalidArgument}, "CostmapRequestOf");
  } else {
    fuzz::Require(std::isfinite(costmap->z_min_m()) && std::isfinite(costmap->z_max_m()), "costmap z is finite");
    fuzz::Require(std::isfinite(costmap->resolution_m()) && costmap->resolution_m() >= 0.0, "resolution >= 0");
  }
  return 0;
}

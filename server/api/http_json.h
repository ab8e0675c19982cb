// The HTTP API's JSON forms of the protos it mirrors, its error body and server-sent event
// framing; the one place that maps our Status to an HTTP status.
//
// Errors are {"error": {"code": "INVALID_ARGUMENT", "message": "..."}}: 400 INVALID_ARGUMENT
// and FAILED_PRECONDITION, 404 NOT_FOUND, 401 UNAUTHENTICATED (with WWW-Authenticate: Bearer),
// 403 PERMISSION_DENIED, 409 ALREADY_EXISTS and ABORTED, 413 / 429 RESOURCE_EXHAUSTED (body too
// large / too many streams), 416 OUT_OF_RANGE, 499 CANCELLED, 501 UNIMPLEMENTED, 503
// UNAVAILABLE, 504 DEADLINE_EXCEEDED, 500 otherwise (UNKNOWN, INTERNAL, DATA_LOSS). Text the caller sent that is
// not valid UTF-8 is written with replacement characters, never refused by the encoder.
// Thread-safety: free functions.
#pragma once

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <string_view>

#include "common/packed_cells.h"
#include "mapserver/v1/admin.pb.h"
#include "mapserver/v1/common.pb.h"
#include "common/status.h"
#include "server/http/http_types.h"

namespace mapserver::api {

// `bytes` in standard base64 (RFC 4648, with '=' padding).
std::string Base64Of(std::string_view bytes);

namespace v1 = ::mapserver::v1;

inline constexpr char kJsonType[] = "application/json";
inline constexpr char kOctetStreamType[] = "application/octet-stream";

// The HTTP status of an error code (see the file comment).
int HttpStatusOf(StatusCode code);

// `value` as JSON text; invalid UTF-8 in strings is replaced, not thrown.
std::string JsonText(const nlohmann::json& value);

http::Response JsonResponse(const nlohmann::json& body, int status = 200);
http::Response ErrorResponse(const Status& status);
std::string ErrorJsonText(const Status& status);

nlohmann::json ToJson(const v1::MapInfo& info);
nlohmann::json ToJson(const PackedCell& cell);
// Appends the cell as JSON text, written directly (no JSON tree: region answers hold thousands
// of cells): the keys of ToJson(cell) in the same order; each number is the shortest text that
// reads back as the cell's float (ToJson's tree writes the float widened to double instead).
void AppendCellJson(const PackedCell& cell, std::string* out);
nlohmann::json ToJson(const v1::Transform& t);
nlohmann::json ToJson(const v1::PoseEstimate& pose);
nlohmann::json ToJson(const v1::ProbabilitiesSourceRun& run);
// The decoded cells of `packed` as a JSON array (DATA_LOSS when the bytes do not match count).
StatusOr<nlohmann::json> CellsToJson(const v1::PackedCells& packed);

// One server-sent event ("event: <event>\n[id: <id>\n]data: <data>\n\n").
std::string SseEvent(const char* event, const std::string& data, std::optional<uint64_t> id = std::nullopt);

}  // namespace mapserver::api

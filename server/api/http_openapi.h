// The OpenAPI 3.0 document of the HTTP API (served at /api/v1/openapi.json): every path,
// parameter, answer and error the routes of http_api.h have. Built once at start-up.
// Thread-safety: free functions.
#pragma once

#include <string>
#include <vector>

namespace mapserver::api {

// The document as JSON text (indented).
std::string OpenApiDocument();

// The paths (OpenAPI templates, e.g. "/api/v1/maps/{map_id}") the document describes.
std::vector<std::string> ApiPaths();

}  // namespace mapserver::api

// Fuzz target: a server config file's text -> ApplyConfigJson (JSON with comments, duplicate
// keys, the schema of server/config.h), then ValidateServerConfig and ServerConfigToJson.
//
// Properties beyond "no crash": errors are INVALID_ARGUMENT; a config the parser accepts
// dumps to JSON that parses back to the same config (the dump is what the server logs as its
// effective configuration).
#include "server/config.h"
#include "tests/fuzz/fuzz_check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapserver;
  const std::string_view text = fuzz::AsBytes(data, size);
  ServerConfig config;
  const Status applied = ApplyConfigJson(text, &config);
  if (!applied.ok()) {
    fuzz::RequireDocumentedError(applied, {StatusCode::kInvalidArgument}, "ApplyConfigJson");
    return 0;
  }
  const Status valid = ValidateServerConfig(config);
  fuzz::RequireDocumentedError(valid, {StatusCode::kInvalidArgument}, "ValidateServerConfig");
  const std::string dumped = ServerConfigToJson(config);
  ServerConfig again;
  fuzz::Require(ApplyConfigJson(dumped, &again).ok(), "the dump of an accepted config parses");
  fuzz::Require(ServerConfigToJson(again) == dumped, "dump -> parse -> dump is the same text");
  return 0;
}

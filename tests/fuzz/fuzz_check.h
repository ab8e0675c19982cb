// Shared pieces of the libFuzzer targets: the input as bytes, the oracles that turn a wrong
// answer into a crash (so that libFuzzer keeps the input), and a per-process scratch file for
// the readers that only take a path.
// Thread-safety: one fuzzer thread; nothing here is shared.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <initializer_list>
#include <string>
#include <string_view>

#include "common/status.h"

namespace mapserver::fuzz {

inline std::string_view AsBytes(const uint8_t* data, size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

// memcmp that accepts the null data() of empty vectors.
inline bool SameBytes(const void* a, const void* b, size_t n) { return n == 0 || std::memcmp(a, b, n) == 0; }

// Aborts with `what` when `condition` is false: a broken property is a finding like a crash.
inline void Require(bool condition, std::string_view what) {
  if (condition) return;
  std::fprintf(stderr, "fuzz property violated: %.*s\n", static_cast<int>(what.size()), what.data());
  std::abort();
}

// A failing call must say why with one of the codes its header documents: any other code (an
// INTERNAL from an exception the reader caught, an UNKNOWN) or an empty message is a finding.
inline void RequireDocumentedError(const Status& status, std::initializer_list<StatusCode> documented,
                                   std::string_view call) {
  if (status.ok()) return;
  bool known = false;
  for (StatusCode code : documented) known = known || status.code() == code;
  if (known && !status.message().empty()) return;
  std::fprintf(stderr, "%.*s: undocumented error %s\n", static_cast<int>(call.size()), call.data(),
               status.ToString().c_str());
  std::abort();
}

// A file in $TMPDIR (or /tmp) named after the process, rewritten for every input. For the
// readers whose public entry takes a path. Removed when the fuzzer exits normally.
class ScratchFile {
 public:
  explicit ScratchFile(std::string_view suffix) {
    const char* tmp = std::getenv("TMPDIR");
    path_ = std::string(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp") + "/mapserver-fuzz-" +
            std::to_string(::getpid()) + std::string(suffix);
  }
  ~ScratchFile() { std::remove(path_.c_str()); }
  ScratchFile(const ScratchFile&) = delete;
  ScratchFile& operator=(const ScratchFile&) = delete;

  // Replaces the file's content; false when it cannot be written (the input is then skipped).
  bool Write(std::string_view bytes) const {
    std::ofstream out(path_, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    return static_cast<bool>(out);
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

}  // namespace mapserver::fuzz

// In-memory xz (LZMA2 container) decompression on liblzma, for `.pcd.xz` and friends.
// Thread-safety: free functions without shared state.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "common/status.h"

namespace mapserver::readers {

// Default cap on the decompressed size, so that a corrupt or hostile file cannot exhaust memory.
inline constexpr uint64_t kDefaultMaxXzOutputBytes = uint64_t{4} << 30;  // 4 GiB

// True when `data` starts with the xz stream magic (FD 37 7A 58 5A 00).
bool HasXzMagic(std::string_view data);

// Decompresses a whole xz stream (concatenated streams are accepted). `name` is used in error
// messages (normally the file path). Errors: INVALID_ARGUMENT for data that is not xz or is
// corrupt, DATA_LOSS when the stream ends early, RESOURCE_EXHAUSTED beyond `max_output_bytes`;
// each message names `name` and the compressed byte offset where decoding stopped.
StatusOr<std::string> DecompressXz(std::string_view compressed, const std::string& name,
                                   uint64_t max_output_bytes = kDefaultMaxXzOutputBytes);

// Reads `path` and, when it is xz-compressed (by magic, whatever its extension), decompresses it
// in memory. Errors as ReadFileToString and DecompressXz.
StatusOr<std::string> ReadFileMaybeXz(const std::string& path,
                                      uint64_t max_output_bytes = kDefaultMaxXzOutputBytes);

// Compresses `data` into an xz stream at `preset` (0..9), for tests and exports.
// Errors: INTERNAL when liblzma fails.
StatusOr<std::string> CompressXz(std::string_view data, uint32_t preset = 6);

}  // namespace mapserver::readers

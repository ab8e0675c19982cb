// LZF (liblzf format) compression, as used by PCD `DATA binary_compressed`.
// Thread-safety: free functions without shared state.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "common/status.h"

namespace mapserver::readers {

// Decompresses `compressed` into exactly `uncompressed_size` bytes. `name` and `base_offset` (the
// file offset of `compressed[0]`) locate errors: INVALID_ARGUMENT for a corrupt stream or a size
// mismatch, DATA_LOSS when the stream stops inside a run; messages name the byte offset.
StatusOr<std::string> LzfDecompress(std::string_view compressed, size_t uncompressed_size,
                                    const std::string& name, uint64_t base_offset);

// Compresses `data` (greedy, hash-table match finder). Always succeeds.
std::string LzfCompress(std::string_view data);

}  // namespace mapserver::readers

// Small pieces for secrets and the files that hold them: durable atomic file writes, random
// tokens from OpenSSL's generator, SHA-256, constant-time comparison.
// Thread-safety: free functions.
#pragma once

#include <string>
#include <string_view>

#include "common/status.h"

namespace mapserver {

// Writes `content` to `path` atomically and durably (temporary file with mode 0600, fsync,
// rename, fsync of the folder). UNAVAILABLE naming the file on failure.
Status WriteFileDurably(const std::string& path, std::string_view content);

// Renames `from` to `to` (replacing it) and syncs the folder, so that the new name survives a
// crash. UNAVAILABLE naming both on failure.
Status RenameDurably(const std::string& from, const std::string& to);

// `bytes` random bytes from OpenSSL's generator as lowercase hex (2 * bytes digits).
std::string RandomHex(size_t bytes);

// A new bearer token for the admin and viewer token files: 32 random hex digits.
std::string NewSecretToken();

// SHA-256 of `bytes` as 64 lowercase hex digits.
std::string Sha256Hex(std::string_view bytes);

// Compares in time that depends only on the lengths (for secrets).
bool ConstantTimeEquals(std::string_view a, std::string_view b);

}  // namespace mapserver

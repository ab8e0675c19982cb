// Shared plumbing of the dataset readers: whole-file I/O, little/big-endian decoding, and
// error messages that name the file, the byte offset and (for text) the line.
//
// Not part of the readers' public API; other folders should use the format readers instead.
// Thread-safety: free functions without shared state.
#pragma once

#include <bit>
#include <exception>
#include <cstdint>
#include <cstring>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "common/status.h"

namespace mapserver::readers {

// Reads the whole file into memory. Errors: NOT_FOUND when `path` does not exist,
// INVALID_ARGUMENT when it is not a regular file, DATA_LOSS when reading fails part way.
StatusOr<std::string> ReadFileToString(const std::string& path);

// Writes `data` to `path`, replacing it. Errors: UNAVAILABLE when the file cannot be written.
Status WriteStringToFile(const std::string& path, std::string_view data);

// "<path>: <what> at byte offset <offset>".
Status ErrorAtOffset(StatusCode code, const std::string& path, uint64_t offset,
                     const std::string& what);
// "<path>:<line>: <what> (line <line>, byte offset <offset>)"; `line` counts from 1.
Status ErrorAtLine(StatusCode code, const std::string& path, size_t line, uint64_t offset,
                   const std::string& what);

// Loads of trivially copyable values from unaligned bytes stored with the given byte order.
template <typename T>
T LoadWithByteOrder(const char* bytes, std::endian order) {
  T value;
  if (order == std::endian::native || sizeof(T) == 1) {
    std::memcpy(&value, bytes, sizeof(T));
  } else {
    char swapped[sizeof(T)];
    for (size_t i = 0; i < sizeof(T); ++i) swapped[i] = bytes[sizeof(T) - 1 - i];
    std::memcpy(&value, swapped, sizeof(T));
  }
  return value;
}
template <typename T>
T LoadLittleEndian(const char* bytes) {
  return LoadWithByteOrder<T>(bytes, std::endian::little);
}
template <typename T>
T LoadBigEndian(const char* bytes) {
  return LoadWithByteOrder<T>(bytes, std::endian::big);
}

template <typename T>
void AppendLittleEndian(T value, std::string* out) {
  char bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));
  if constexpr (std::endian::native != std::endian::little && sizeof(T) > 1) {
    for (size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(bytes[i], bytes[sizeof(T) - 1 - i]);
  }
  out->append(bytes, sizeof(T));
}

// One whitespace-separated token of a text file and where it starts.
struct TextToken {
  std::string_view text;
  uint64_t offset = 0;  // byte offset of the first character in the file
};

// One line of a text file without its line break ("\n" or "\r\n").
struct TextLine {
  std::string_view text;
  size_t number = 0;    // counts from 1
  uint64_t offset = 0;  // byte offset of the first character in the file
  bool has_newline = false;

  std::vector<TextToken> Tokens() const;
  // True when the line holds only blanks.
  bool IsBlank() const;
};

// The header line of a binary format (PCD, PLY) that starts at `*pos`: the text up to the next
// '\n' without a trailing '\r'; advances `*pos` past the break and `*line_number` by one.
// nullopt when no line break follows (the caller reports the truncated header).
std::optional<TextLine> NextHeaderLine(std::string_view data, size_t* pos, size_t* line_number);

// Splits `content` into lines; a last line without a break is kept, an empty tail is not.
std::vector<TextLine> SplitLines(std::string_view content);

// Number parsing of one whole token (no trailing characters). Doubles accept "nan"/"inf".
std::optional<double> ParseDouble(std::string_view token);
std::optional<int64_t> ParseInt64(std::string_view token);
std::optional<uint64_t> ParseUint64(std::string_view token);

// Parses every token of `line` as a double into `out` and checks that there are exactly
// `expected` of them (any count when `expected` is 0). Errors (INVALID_ARGUMENT, or DATA_LOSS
// when the line is the unterminated last line of the file and too short or ends in a broken
// number) name path, line and offset.
Status ParseDoublesOfLine(const std::string& path, const TextLine& line,
                          const std::vector<TextToken>& tokens, size_t expected,
                          std::vector<double>* out);

// Runs `body` (returning `R`: a Status or a StatusOr) and turns any exception that escapes it
// (bad_alloc on absurd sizes, ...) into an INTERNAL status naming `path`, so that no reader
// lets an exception out.
template <typename R, typename Fn>
R GuardExceptions(const std::string& path, Fn&& body) {
  try {
    return body();
  } catch (const std::exception& e) {
    return R(InternalError(path + ": unexpected failure while reading: " + e.what()));
  } catch (...) {
    return R(InternalError(path + ": unexpected failure while reading"));
  }
}

}  // namespace mapserver::readers

#include "readers/lzf.h"

#include <algorithm>
#include <vector>

#include "readers/file_util.h"

namespace mapserver::readers {
namespace {

// Format: a control byte c. c < 32: c+1 literal bytes follow. Otherwise a back reference of
// length (c >> 5) + 2 (c >> 5 == 7: plus the next byte) at distance ((c & 31) << 8 | next) + 1.
constexpr size_t kMaxLiteral = 32;
constexpr size_t kMaxOffset = 8192;
constexpr size_t kMaxMatch = 264;  // 7 + 255 + 2

}  // namespace

StatusOr<std::string> LzfDecompress(std::string_view compressed, size_t uncompressed_size,
                                    const std::string& name, uint64_t base_offset) {
  return GuardExceptions<StatusOr<std::string>>(name, [&]() -> StatusOr<std::string> {
    std::string out(uncompressed_size, '\0');
    size_t ip = 0;
    size_t op = 0;
    const auto byte_at = [&](size_t i) { return static_cast<unsigned char>(compressed[i]); };
    while (ip < compressed.size()) {
      const size_t control_at = ip;
      const unsigned ctrl = byte_at(ip++);
      if (ctrl < 32) {
        const size_t len = ctrl + 1;
        if (ip + len > compressed.size()) {
          return ErrorAtOffset(StatusCode::kDataLoss, name, base_offset + control_at,
                               "LZF literal run runs past the end of the compressed data");
        }
        if (op + len > out.size()) {
          return ErrorAtOffset(StatusCode::kInvalidArgument, name, base_offset + control_at,
                               "LZF data decompresses to more than the declared " +
                                   std::to_string(uncompressed_size) + " bytes");
        }
        std::copy_n(compressed.data() + ip, len, out.data() + op);
        ip += len;
        op += len;
        continue;
      }
      size_t len = ctrl >> 5;
      if (len == 7) {
        if (ip >= compressed.size()) {
          return ErrorAtOffset(StatusCode::kDataLoss, name, base_offset + control_at,
                               "LZF back reference cut off");
        }
        len += byte_at(ip++);
      }
      if (ip >= compressed.size()) {
        return ErrorAtOffset(StatusCode::kDataLoss, name, base_offset + control_at,
                             "LZF back reference cut off");
      }
      const size_t distance = ((static_cast<size_t>(ctrl & 31u) << 8) | byte_at(ip++)) + 1;
      len += 2;
      if (distance > op) {
        return ErrorAtOffset(StatusCode::kInvalidArgument, name, base_offset + control_at,
                             "LZF back reference points before the start of the data");
      }
      if (op + len > out.size()) {
        return ErrorAtOffset(StatusCode::kInvalidArgument, name, base_offset + control_at,
                             "LZF data decompresses to more than the declared " +
                                 std::to_string(uncompressed_size) + " bytes");
      }
      // Byte by byte: the source may overlap the destination (run-length style references).
      for (size_t k = 0; k < len; ++k, ++op) out[op] = out[op - distance];
    }
    if (op != out.size()) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, base_offset + compressed.size(),
                           "LZF data ends after " + std::to_string(op) + " of " +
                               std::to_string(uncompressed_size) + " bytes");
    }
    return out;
  });
}

std::string LzfCompress(std::string_view data) {
  std::string out;
  out.reserve(data.size() + data.size() / 16 + 16);
  constexpr size_t kHashBits = 14;
  std::vector<int64_t> last(size_t{1} << kHashBits, -1);
  const auto u8 = [&](size_t i) { return static_cast<unsigned char>(data[i]); };
  const auto hash = [&](size_t i) {
    const uint32_t v = (uint32_t{u8(i)} << 16) | (uint32_t{u8(i + 1)} << 8) | u8(i + 2);
    return static_cast<size_t>((v * 2654435761u) >> (32 - kHashBits));
  };
  size_t literal_start = 0;
  const auto flush_literals = [&](size_t end) {
    while (literal_start < end) {
      const size_t n = std::min(kMaxLiteral, end - literal_start);
      out.push_back(static_cast<char>(n - 1));
      out.append(data.substr(literal_start, n));
      literal_start += n;
    }
  };
  size_t i = 0;
  while (i + 2 < data.size()) {
    const size_t h = hash(i);
    const int64_t candidate = last[h];
    last[h] = static_cast<int64_t>(i);
    if (candidate >= 0) {
      const size_t ref = static_cast<size_t>(candidate);
      const size_t distance = i - ref;
      if (distance >= 1 && distance <= kMaxOffset && data[ref] == data[i] &&
          data[ref + 1] == data[i + 1] && data[ref + 2] == data[i + 2]) {
        size_t len = 3;
        while (len < kMaxMatch && i + len < data.size() && data[ref + len] == data[i + len]) ++len;
        flush_literals(i);
        const size_t code_len = len - 2;
        const size_t off = distance - 1;
        if (code_len < 7) {
          out.push_back(static_cast<char>((code_len << 5) | (off >> 8)));
        } else {
          out.push_back(static_cast<char>((7u << 5) | (off >> 8)));
          out.push_back(static_cast<char>(code_len - 7));
        }
        out.push_back(static_cast<char>(off & 0xFF));
        i += len;
        literal_start = i;
        continue;
      }
    }
    ++i;
  }
  flush_literals(data.size());
  return out;
}

}  // namespace mapserver::readers

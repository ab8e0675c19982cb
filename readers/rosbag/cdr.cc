#include "readers/rosbag/cdr.h"

#include <algorithm>
#include <bit>
#include <cstdio>
#include <cstring>

namespace mapserver::readers {
namespace {

constexpr size_t kHeaderBytes = 4;

}  // namespace

StatusOr<CdrReader> CdrReader::Open(std::span<const uint8_t> message) {
  if (message.size() < kHeaderBytes) {
    return InvalidArgumentError("CDR message of " + std::to_string(message.size()) +
                                " bytes is shorter than its 4-byte encapsulation header");
  }
  const unsigned representation = static_cast<unsigned>(message[0]) << 8 | message[1];
  char hex[8];
  std::snprintf(hex, sizeof(hex), "%04x", representation);
  size_t max_align = 0;
  switch (representation) {
    case 0x0001: max_align = 8; break;  // CDR_LE (XCDR1)
    case 0x0007: max_align = 4; break;  // PLAIN_CDR2_LE (XCDR2)
    case 0x0000:
    case 0x0006:
      return InvalidArgumentError(std::string("big-endian CDR messages are not read (representation 0x") + hex + ")");
    default:
      return InvalidArgumentError(std::string("unknown CDR representation 0x") + hex);
  }
  return CdrReader(message.subspan(kHeaderBytes), max_align);
}

void CdrReader::Fail(const char* what, size_t size, size_t start) {
  if (!error_.empty()) return;
  error_ = std::string("truncated: ") + what + " (" + std::to_string(size) + " bytes at byte " +
           std::to_string(start + kHeaderBytes) + " of " + std::to_string(body_.size() + kHeaderBytes) + ")";
}

const uint8_t* CdrReader::Take(size_t size, size_t align, const char* what) {
  if (!error_.empty()) return nullptr;
  align = std::min(align, max_align_);
  const size_t start = align > 1 ? (at_ + align - 1) / align * align : at_;
  if (start > body_.size() || body_.size() - start < size) {
    Fail(what, size, start);
    return nullptr;
  }
  at_ = start + size;
  return body_.data() + start;
}

uint8_t CdrReader::U8(const char* what) {
  const uint8_t* p = Take(1, 1, what);
  return p != nullptr ? *p : 0;
}

uint16_t CdrReader::U16(const char* what) {
  const uint8_t* p = Take(2, 2, what);
  return p != nullptr ? static_cast<uint16_t>(p[0] | p[1] << 8) : 0;
}

uint32_t CdrReader::U32(const char* what) {
  const uint8_t* p = Take(4, 4, what);
  if (p == nullptr) return 0;
  return static_cast<uint32_t>(p[0]) | static_cast<uint32_t>(p[1]) << 8 | static_cast<uint32_t>(p[2]) << 16 |
         static_cast<uint32_t>(p[3]) << 24;
}

double CdrReader::F64(const char* what) {
  const uint8_t* p = Take(8, 8, what);
  if (p == nullptr) return 0.0;
  uint64_t bits = 0;
  for (int i = 7; i >= 0; --i) bits = bits << 8 | p[i];
  return std::bit_cast<double>(bits);
}

std::string CdrReader::String(const char* what) {
  const uint32_t length = U32(what);
  if (length == 0) return {};  // some writers give an empty string no terminator
  const uint8_t* p = Take(length, 1, what);
  if (p == nullptr) return {};
  // The length counts the terminating NUL.
  const size_t chars = p[length - 1] == 0 ? length - 1 : length;
  return std::string(reinterpret_cast<const char*>(p), chars);
}

uint32_t CdrReader::SequenceCount(const char* what, size_t min_element_bytes) {
  const uint32_t count = U32(what);
  if (!error_.empty()) return 0;
  const size_t left = body_.size() - at_;
  if (min_element_bytes > 0 && count > left / min_element_bytes) {
    error_ = std::string("truncated: ") + what + " of " + std::to_string(count) + " elements in " +
             std::to_string(left) + " bytes left";
    return 0;
  }
  return count;
}

std::span<const uint8_t> CdrReader::Bytes(size_t n, const char* what) {
  const uint8_t* p = Take(n, 1, what);
  return p != nullptr ? std::span<const uint8_t>(p, n) : std::span<const uint8_t>();
}

}  // namespace mapserver::readers

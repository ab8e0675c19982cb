// Reads one CDR-encoded ROS 2 message, as rosbag2 stores them (serialization format "cdr"): a
// 4-byte encapsulation header, then the fields in declaration order. Strings are a uint32 length
// (with the terminating NUL) and the bytes; sequences a uint32 count and the elements; fixed
// arrays the elements alone. Each primitive is aligned to its size, counted from after the header,
// up to 8 bytes in XCDR1 (representation 0x0001, CDR_LE: what ROS 2's middlewares write) and up
// to 4 in XCDR2 (0x0007, PLAIN_CDR2_LE). Big-endian messages (0x0000, 0x0006) are refused.
//
// A read past the end leaves the value 0, makes ok() false and remembers the first failure (what
// was read, at which byte), so decoders read a whole message and check once.
// Thread-safety: one reader per thread.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "common/status.h"

namespace mapserver::readers {

class CdrReader {
 public:
  // INVALID_ARGUMENT for a message shorter than its header or of another representation.
  static StatusOr<CdrReader> Open(std::span<const uint8_t> message);

  uint8_t U8(const char* what);
  bool Bool(const char* what) { return U8(what) != 0; }
  int8_t I8(const char* what) { return static_cast<int8_t>(U8(what)); }
  uint16_t U16(const char* what);
  uint32_t U32(const char* what);
  int32_t I32(const char* what) { return static_cast<int32_t>(U32(what)); }
  double F64(const char* what);
  std::string String(const char* what);
  // A sequence's count, refused (ok() false) when its elements of at least `min_element_bytes`
  // each could not fit in what is left.
  uint32_t SequenceCount(const char* what, size_t min_element_bytes);
  // The next `n` bytes (uint8[] payloads), empty when fewer are left.
  std::span<const uint8_t> Bytes(size_t n, const char* what);

  bool ok() const { return error_.empty(); }
  const std::string& error() const { return error_; }

 private:
  CdrReader(std::span<const uint8_t> body, size_t max_align) : body_(body), max_align_(max_align) {}
  // Aligns for a primitive of `size` bytes and reserves them; nullptr (and the error) when they
  // are not there.
  const uint8_t* Take(size_t size, size_t align, const char* what);
  void Fail(const char* what, size_t size, size_t start);

  std::span<const uint8_t> body_;
  size_t max_align_;
  size_t at_ = 0;
  std::string error_;
};

}  // namespace mapserver::readers

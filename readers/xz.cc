#include "readers/xz.h"

#include <lzma.h>

#include <algorithm>

#include "readers/file_util.h"

namespace mapserver::readers {
namespace {

// Frees the decoder state on every return path.
class LzmaStream {
 public:
  LzmaStream() = default;
  ~LzmaStream() { lzma_end(&stream_); }
  LzmaStream(const LzmaStream&) = delete;
  LzmaStream& operator=(const LzmaStream&) = delete;
  lzma_stream* get() { return &stream_; }

 private:
  lzma_stream stream_ = LZMA_STREAM_INIT;
};

}  // namespace

bool HasXzMagic(std::string_view data) {
  static constexpr unsigned char kMagic[6] = {0xFD, '7', 'z', 'X', 'Z', 0x00};
  if (data.size() < sizeof(kMagic)) return false;
  for (size_t i = 0; i < sizeof(kMagic); ++i) {
    if (static_cast<unsigned char>(data[i]) != kMagic[i]) return false;
  }
  return true;
}

StatusOr<std::string> DecompressXz(std::string_view compressed, const std::string& name,
                                   uint64_t max_output_bytes) {
  return GuardExceptions<StatusOr<std::string>>(name, [&]() -> StatusOr<std::string> {
    if (!HasXzMagic(compressed)) {
      return ErrorAtOffset(StatusCode::kInvalidArgument, name, 0, "not an xz stream (bad magic)");
    }
    LzmaStream stream;
    lzma_ret ret = lzma_stream_decoder(stream.get(), UINT64_MAX, LZMA_CONCATENATED);
    if (ret != LZMA_OK) return InternalError(name + ": cannot start the xz decoder");

    std::string out;
    // Compressed point clouds shrink about 3x; start there and grow.
    out.resize(std::min<uint64_t>(max_output_bytes, std::max<uint64_t>(4096, compressed.size() * 3)));
    lzma_stream* s = stream.get();
    s->next_in = reinterpret_cast<const uint8_t*>(compressed.data());
    s->avail_in = compressed.size();
    s->next_out = reinterpret_cast<uint8_t*>(out.data());
    s->avail_out = out.size();
    while (true) {
      // All input is there from the start, so LZMA_FINISH throughout: the decoder returns
      // LZMA_OK while it makes progress, LZMA_BUF_ERROR when it cannot (input ran out early).
      ret = lzma_code(s, LZMA_FINISH);
      const uint64_t in_offset = s->total_in;
      if (ret == LZMA_STREAM_END) break;
      if (ret == LZMA_OK || ret == LZMA_BUF_ERROR) {
        if (s->avail_out == 0) {
          if (out.size() >= max_output_bytes) {
            return ErrorAtOffset(StatusCode::kResourceExhausted, name, in_offset,
                                 "decompressed data exceeds " + std::to_string(max_output_bytes) +
                                     " bytes");
          }
          const size_t used = out.size();
          out.resize(static_cast<size_t>(std::min<uint64_t>(max_output_bytes, uint64_t{used} * 2)));
          s->next_out = reinterpret_cast<uint8_t*>(out.data()) + used;
          s->avail_out = out.size() - used;
          continue;
        }
        if (ret == LZMA_BUF_ERROR) {
          return ErrorAtOffset(StatusCode::kDataLoss, name, in_offset,
                               "xz stream ends early (truncated file)");
        }
        continue;
      }
      switch (ret) {
        case LZMA_MEM_ERROR:
          return ErrorAtOffset(StatusCode::kResourceExhausted, name, in_offset,
                               "out of memory in the xz decoder");
        case LZMA_FORMAT_ERROR:
          return ErrorAtOffset(StatusCode::kInvalidArgument, name, in_offset, "not an xz stream");
        case LZMA_OPTIONS_ERROR:
          return ErrorAtOffset(StatusCode::kInvalidArgument, name, in_offset,
                               "unsupported xz options");
        case LZMA_DATA_ERROR:
          return ErrorAtOffset(StatusCode::kInvalidArgument, name, in_offset,
                               "corrupt xz data");
        default:
          return ErrorAtOffset(StatusCode::kInternal, name, in_offset,
                               "xz decoder error " + std::to_string(static_cast<int>(ret)));
      }
    }
    out.resize(static_cast<size_t>(s->total_out));
    return out;
  });
}

StatusOr<std::string> ReadFileMaybeXz(const std::string& path, uint64_t max_output_bytes) {
  StatusOr<std::string> data = ReadFileToString(path);
  if (!data.ok()) return data.status();
  if (!HasXzMagic(*data)) return data;
  return DecompressXz(*data, path, max_output_bytes);
}

StatusOr<std::string> CompressXz(std::string_view data, uint32_t preset) {
  return GuardExceptions<StatusOr<std::string>>("xz", [&]() -> StatusOr<std::string> {
    std::string out(lzma_stream_buffer_bound(data.size()), '\0');
    size_t out_pos = 0;
    const lzma_ret ret = lzma_easy_buffer_encode(
        preset, LZMA_CHECK_CRC64, nullptr, reinterpret_cast<const uint8_t*>(data.data()),
        data.size(), reinterpret_cast<uint8_t*>(out.data()), &out_pos, out.size());
    if (ret != LZMA_OK) {
      return InternalError("xz compression failed: error " + std::to_string(static_cast<int>(ret)));
    }
    out.resize(out_pos);
    return out;
  });
}

}  // namespace mapserver::readers

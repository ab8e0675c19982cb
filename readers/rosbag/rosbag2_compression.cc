// rosbag2's own compression (metadata.yaml compression_format zstd): per message (the data of
// each message a zstd frame) or per file (each storage file compressed whole, `NAME.db3.zstd`).
#include <zstd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <utility>

#include "readers/rosbag/ros2_storage.h"

namespace mapserver::readers {
namespace {

namespace fs = std::filesystem;

// One message decompresses to at most this (a PointCloud2 of a 128-beam LiDAR is ~10 MB).
constexpr size_t kMaxMessageBytes = size_t{256} << 20;

// Decompresses each message of a storage before its reader sees it.
class DecompressedMessages final : public Ros2Storage {
 public:
  explicit DecompressedMessages(std::unique_ptr<Ros2Storage> inner) : inner_(std::move(inner)) {}

  const std::map<std::string, TopicInfo>& topics() const override { return inner_->topics(); }

  bool ForEach(const std::string& topic, const MessageFn& each, std::string* error) override {
    size_t index = 0;
    std::string failure;
    std::vector<uint8_t> plain;
    const bool read = inner_->ForEach(
        topic,
        [&](std::span<const uint8_t> data) {
          Status s = ZstdDecompress(data, &plain, kMaxMessageBytes);
          if (!s.ok()) {
            failure = topic + " message " + std::to_string(index) + ": " + s.message();
            return false;
          }
          ++index;
          return each(plain);
        },
        error);
    if (!read) return false;
    if (!failure.empty()) {
      *error = failure;
      return false;
    }
    return true;
  }

  bool Read(const std::string& topic, size_t index, std::vector<uint8_t>* bytes, std::string* error) override {
    std::vector<uint8_t> packed;
    if (!inner_->Read(topic, index, &packed, error)) return false;
    Status s = ZstdDecompress(packed, bytes, kMaxMessageBytes);
    if (!s.ok()) {
      *error = topic + " message " + std::to_string(index) + ": " + s.message();
      return false;
    }
    return true;
  }

 private:
  std::unique_ptr<Ros2Storage> inner_;
};

}  // namespace

Status ZstdDecompress(std::span<const uint8_t> frame, std::vector<uint8_t>* out, size_t max_bytes) {
  out->clear();
  ZSTD_DStream* stream = ZSTD_createDStream();
  if (stream == nullptr) return InternalError("zstd: no decompression stream");
  ZSTD_inBuffer in{frame.data(), frame.size(), 0};
  std::vector<uint8_t> buffer(ZSTD_DStreamOutSize());
  size_t hint = 1;
  while (in.pos < in.size) {
    ZSTD_outBuffer o{buffer.data(), buffer.size(), 0};
    hint = ZSTD_decompressStream(stream, &o, &in);
    if (ZSTD_isError(hint)) break;
    out->insert(out->end(), buffer.begin(), buffer.begin() + static_cast<std::ptrdiff_t>(o.pos));
    if (out->size() > max_bytes) {
      ZSTD_freeDStream(stream);
      return DataLossError("zstd: decompresses to more than " + std::to_string(max_bytes) + " bytes");
    }
  }
  ZSTD_freeDStream(stream);
  if (ZSTD_isError(hint)) return DataLossError(std::string("zstd: ") + ZSTD_getErrorName(hint));
  if (hint != 0) return DataLossError("zstd: the frame ends early");
  return Status::Ok();
}

StatusOr<fs::path> DecompressFileToTemp(const fs::path& file) {
  std::string pattern = (fs::temp_directory_path() / "mapserver-rosbag2-XXXXXX").string();
  if (mkdtemp(pattern.data()) == nullptr) return UnavailableError("cannot create a temporary folder for " + file.string());
  const fs::path out = fs::path(pattern) / file.stem();  // NAME.db3.zstd -> NAME.db3
  std::ifstream in(file, std::ios::binary);
  std::ofstream sink(out, std::ios::binary);
  if (!in || !sink) return NotFoundError(file.string() + ": cannot open, or cannot write " + out.string());
  ZSTD_DStream* stream = ZSTD_createDStream();
  if (stream == nullptr) return InternalError("zstd: no decompression stream");
  std::vector<uint8_t> packed(ZSTD_DStreamInSize()), plain(ZSTD_DStreamOutSize());
  size_t hint = 0;
  bool any = false;
  while (in.read(reinterpret_cast<char*>(packed.data()), static_cast<std::streamsize>(packed.size())) || in.gcount() > 0) {
    ZSTD_inBuffer b{packed.data(), static_cast<size_t>(in.gcount()), 0};
    any = true;
    while (b.pos < b.size) {
      ZSTD_outBuffer o{plain.data(), plain.size(), 0};
      hint = ZSTD_decompressStream(stream, &o, &b);
      if (ZSTD_isError(hint)) break;
      sink.write(reinterpret_cast<const char*>(plain.data()), static_cast<std::streamsize>(o.pos));
    }
    if (ZSTD_isError(hint)) break;
  }
  ZSTD_freeDStream(stream);
  if (ZSTD_isError(hint)) return DataLossError(file.string() + ": zstd: " + ZSTD_getErrorName(hint));
  if (!any || hint != 0) return DataLossError(file.string() + ": zstd: the file ends early");
  if (!sink.flush()) return UnavailableError("cannot write " + out.string());
  return out;
}

std::unique_ptr<Ros2Storage> DecompressingMessages(std::unique_ptr<Ros2Storage> storage) {
  return std::make_unique<DecompressedMessages>(std::move(storage));
}

}  // namespace mapserver::readers

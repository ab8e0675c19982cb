// MCAP files as a Ros2Storage (ros2_storage.h). The files are scanned once when opened: Schema and
// Channel records name each channel's topic and type, and every Message record, in the data
// section or inside a Chunk, is located (chunk, offset, size) and ordered by its log time; the
// data section ends at Data End (the summary after it repeats what was read). Small messages of
// chunks (transforms, fixes, odometry) are copied while scanning; the others (clouds) are read
// back from the file, or from their chunk, decompressed again unless it is the last one used.
#include <lz4frame.h>
#include <zlib.h>
#include <zstd.h>

#include <algorithm>
#include <fstream>
#include <map>
#include <optional>
#include <utility>

#include "readers/rosbag/ros2_storage.h"

namespace mapserver::readers {
namespace {

namespace fs = std::filesystem;

constexpr char kMagic[] = "\x89MCAP0\r\n";
constexpr size_t kMagicBytes = 8;
constexpr size_t kRecordPrefixBytes = 9;  // opcode + uint64 content length
enum Opcode : uint8_t { kFooter = 0x02, kSchema = 0x03, kChannel = 0x04, kMessage = 0x05, kChunk = 0x06, kDataEnd = 0x0F };
// A Message record's fields before its data: channel_id, sequence, log_time, publish_time.
constexpr size_t kMessageFieldBytes = 2 + 4 + 8 + 8;
// Chunked messages up to this size are kept in memory from the scan on.
constexpr uint64_t kKeptMessageBytes = 64 * 1024;
constexpr int64_t kInMemory = -2;  // Location::chunk of a kept message
// A chunk's records are decompressed into memory whole: larger ones are refused (rosbag2 writes
// chunks of about 1 MB by default; a damaged size field must not ask for terabytes).
constexpr uint64_t kMaxChunkBytes = uint64_t{256} << 20;

uint64_t Le(const uint8_t* p, size_t bytes) {
  uint64_t v = 0;
  for (size_t i = bytes; i-- > 0;) v = v << 8 | p[i];
  return v;
}

// The fields of one record's content, little endian and unaligned as MCAP writes them. A read
// past the end gives 0 / empty and makes ok() false.
class Fields {
 public:
  explicit Fields(std::span<const uint8_t> content) : content_(content) {}
  uint16_t U16() { return static_cast<uint16_t>(Take(2)); }
  uint32_t U32() { return static_cast<uint32_t>(Take(4)); }
  uint64_t U64() { return Take(8); }
  std::string String() {
    const std::span<const uint8_t> bytes = Bytes(U32());
    return std::string(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  }
  std::span<const uint8_t> Bytes(uint64_t n) {
    if (!ok_ || n > content_.size() - at_) {
      ok_ = false;
      return {};
    }
    const std::span<const uint8_t> out = content_.subspan(at_, n);
    at_ += n;
    return out;
  }
  size_t at() const { return at_; }
  bool ok() const { return ok_; }

 private:
  uint64_t Take(size_t bytes) {
    const std::span<const uint8_t> b = Bytes(bytes);
    return b.size() == bytes ? Le(b.data(), bytes) : 0;
  }
  std::span<const uint8_t> content_;
  size_t at_ = 0;
  bool ok_ = true;
};

class McapStorage final : public Ros2Storage {
 public:
  static StatusOr<std::unique_ptr<Ros2Storage>> Open(const std::vector<fs::path>& files) {
    std::unique_ptr<McapStorage> storage(new McapStorage());
    for (const fs::path& path : files) {
      storage->files_.push_back({path.string(), std::ifstream(path, std::ios::binary)});
      MAPSERVER_RETURN_IF_ERROR(storage->ScanFile(storage->files_.size() - 1));
    }
    for (auto& [topic, locations] : storage->messages_) {
      std::stable_sort(locations.begin(), locations.end(),
                       [](const Location& a, const Location& b) { return a.log_time < b.log_time; });
    }
    return std::unique_ptr<Ros2Storage>(std::move(storage));
  }

  const std::map<std::string, TopicInfo>& topics() const override { return topics_; }

  bool ForEach(const std::string& topic, const MessageFn& each, std::string* error) override {
    const auto it = messages_.find(topic);
    if (it == messages_.end()) return true;
    std::vector<uint8_t> loose;
    for (const Location& at : it->second) {
      StatusOr<std::span<const uint8_t>> data = DataOf(at, &loose);
      if (!data.ok()) {
        *error = data.status().message();
        return false;
      }
      if (!each(*data)) return true;
    }
    return true;
  }

  bool Read(const std::string& topic, size_t index, std::vector<uint8_t>* bytes, std::string* error) override {
    const auto it = messages_.find(topic);
    const size_t count = it == messages_.end() ? 0 : it->second.size();
    if (index >= count) {
      *error = topic + ": no message " + std::to_string(index) + " (the topic has " + std::to_string(count) + ")";
      return false;
    }
    std::vector<uint8_t> loose;
    StatusOr<std::span<const uint8_t>> data = DataOf(it->second[index], &loose);
    if (!data.ok()) {
      *error = data.status().message();
      return false;
    }
    bytes->assign(data->begin(), data->end());
    return true;
  }

 private:
  struct File {
    std::string path;
    std::ifstream in;
  };
  // A message's data: in chunk `chunk` (its decompressed records), for chunk -1 in the file, for
  // kInMemory in kept_.
  struct Location {
    size_t file = 0;
    int64_t chunk = -1;
    uint64_t offset = 0;
    uint64_t size = 0;
    uint64_t log_time = 0;
  };
  struct Chunk {
    size_t file = 0;
    uint64_t offset = 0;  // of the compressed records in the file
    uint64_t compressed_size = 0, uncompressed_size = 0;
    uint32_t crc = 0;
    std::string compression;
  };
  struct ChannelInfo {
    std::string topic;
  };

  McapStorage() = default;

  StatusOr<std::vector<uint8_t>> ReadBytes(size_t file, uint64_t offset, uint64_t size) {
    File& f = files_[file];
    if (size > file_bytes_[file] || offset > file_bytes_[file] - size) {
      return DataLossError(f.path + ": " + std::to_string(size) + " bytes at byte " + std::to_string(offset) +
                           " run past the end (" + std::to_string(file_bytes_[file]) + " bytes)");
    }
    std::vector<uint8_t> out(size);
    f.in.clear();
    f.in.seekg(static_cast<std::streamoff>(offset));
    f.in.read(reinterpret_cast<char*>(out.data()), static_cast<std::streamsize>(size));
    if (!f.in) return DataLossError(f.path + ": cannot read " + std::to_string(size) + " bytes at byte " + std::to_string(offset));
    return out;
  }

  Status ScanFile(size_t file) {
    File& f = files_[file];
    if (!f.in) return NotFoundError(f.path + ": cannot open");
    f.in.seekg(0, std::ios::end);
    file_bytes_.push_back(static_cast<uint64_t>(f.in.tellg()));
    StatusOr<std::vector<uint8_t>> magic = ReadBytes(file, 0, kMagicBytes);
    if (!magic.ok() || std::string(magic->begin(), magic->end()) != std::string(kMagic, kMagicBytes)) {
      return NotFoundError(f.path + ": not an MCAP file (no leading magic)");
    }
    uint64_t at = kMagicBytes;
    while (true) {
      if (file_bytes_[file] - at < kRecordPrefixBytes) {
        return DataLossError(f.path + ": ends at byte " + std::to_string(at) + " before its Data End and Footer records");
      }
      StatusOr<std::vector<uint8_t>> prefix = ReadBytes(file, at, kRecordPrefixBytes);
      if (!prefix.ok()) return prefix.status();
      const uint8_t op = (*prefix)[0];
      const uint64_t length = Le(prefix->data() + 1, 8);
      const uint64_t content = at + kRecordPrefixBytes;
      if (length > file_bytes_[file] - content) {
        return DataLossError(f.path + ": the record at byte " + std::to_string(at) + " (opcode " + std::to_string(op) +
                             ", " + std::to_string(length) + " bytes) runs past the end");
      }
      if (op == kDataEnd || op == kFooter) return Status::Ok();
      if (op == kChunk) {
        MAPSERVER_RETURN_IF_ERROR(ScanChunk(file, content, length));
      } else if (op == kSchema || op == kChannel || op == kMessage) {
        // A loose message's data is not read now, only its fields.
        const uint64_t read = op == kMessage ? std::min<uint64_t>(length, kMessageFieldBytes) : length;
        StatusOr<std::vector<uint8_t>> bytes = ReadBytes(file, content, read);
        if (!bytes.ok()) return bytes.status();
        MAPSERVER_RETURN_IF_ERROR(Record(op, *bytes, length, Location{file, -1, content, 0, 0}, at));
      }
      at = content + length;
    }
  }

  Status ScanChunk(size_t file, uint64_t content, uint64_t length) {
    const File& f = files_[file];
    StatusOr<std::vector<uint8_t>> head = ReadBytes(file, content, std::min<uint64_t>(length, 8 + 8 + 8 + 4 + 4));
    if (!head.ok()) return head.status();
    Fields fields(*head);
    fields.U64();
    fields.U64();
    Chunk chunk;
    chunk.file = file;
    chunk.uncompressed_size = fields.U64();
    chunk.crc = fields.U32();
    const uint32_t name_bytes = fields.U32();
    if (!fields.ok() || length < 8 + 8 + 8 + 4 + 4 + uint64_t{name_bytes} + 8) {
      return DataLossError(f.path + ": a Chunk record at byte " + std::to_string(content) + " is too short");
    }
    StatusOr<std::vector<uint8_t>> tail = ReadBytes(file, content + 32, uint64_t{name_bytes} + 8);
    if (!tail.ok()) return tail.status();
    chunk.compression.assign(tail->begin(), tail->begin() + name_bytes);
    if (chunk.uncompressed_size > kMaxChunkBytes) {
      return DataLossError(f.path + ": a Chunk at byte " + std::to_string(content) + " says " +
                           std::to_string(chunk.uncompressed_size) + " bytes uncompressed, more than the " +
                           std::to_string(kMaxChunkBytes) + " read");
    }
    chunk.compressed_size = Le(tail->data() + name_bytes, 8);
    chunk.offset = content + 32 + name_bytes + 8;
    if (chunk.compressed_size > content + length - chunk.offset) {
      return DataLossError(f.path + ": a Chunk's records at byte " + std::to_string(chunk.offset) + " run past the record");
    }
    chunks_.push_back(std::move(chunk));
    const auto index = static_cast<int64_t>(chunks_.size() - 1);
    StatusOr<std::span<const uint8_t>> records = ChunkRecords(index);
    if (!records.ok()) return records.status();
    // Record() reads the span and leaves the cached chunk alone.
    const std::span<const uint8_t> data = *records;
    for (uint64_t at = 0; at < data.size();) {
      if (data.size() - at < kRecordPrefixBytes) return DataLossError(f.path + ": a Chunk's records end inside a record");
      const uint8_t op = data[at];
      const uint64_t size = Le(data.data() + at + 1, 8);
      const uint64_t start = at + kRecordPrefixBytes;
      if (size > data.size() - start) return DataLossError(f.path + ": a record inside a Chunk runs past the chunk");
      const std::span<const uint8_t> record = data.subspan(start, size);
      MAPSERVER_RETURN_IF_ERROR(Record(op, record, size, Location{file, index, start, 0, 0}, content));
      at = start + size;
    }
    return Status::Ok();
  }

  // A Schema, Channel or Message record (`content`: its first bytes, `length`: all of it);
  // `where` for messages.
  Status Record(uint8_t op, std::span<const uint8_t> content, uint64_t length, Location location, uint64_t where) {
    Fields fields(content);
    const std::string& path = files_[location.file].path;
    if (op == kSchema) {
      const uint16_t id = fields.U16();
      std::string name = fields.String();
      if (!fields.ok()) return DataLossError(path + ": a Schema record near byte " + std::to_string(where) + " is too short");
      schemas_[id] = std::move(name);
    } else if (op == kChannel) {
      const uint16_t id = fields.U16();
      const uint16_t schema = fields.U16();
      std::string topic = fields.String();
      std::string encoding = fields.String();
      if (!fields.ok()) return DataLossError(path + ": a Channel record near byte " + std::to_string(where) + " is too short");
      const auto name = schemas_.find(schema);
      TopicInfo& info = topics_[topic];
      info.type = name != schemas_.end() ? Ros1TypeName(name->second) : "message without a schema";
      info.encoding = std::move(encoding);
      channels_[id] = {std::move(topic)};
    } else if (op == kMessage) {
      const uint16_t channel = fields.U16();
      fields.U32();
      location.log_time = fields.U64();
      fields.U64();
      if (!fields.ok()) return DataLossError(path + ": a Message record near byte " + std::to_string(where) + " is too short");
      const auto c = channels_.find(channel);
      if (c == channels_.end()) {
        return DataLossError(path + ": a Message near byte " + std::to_string(where) + " is on channel " +
                             std::to_string(channel) + ", which no Channel record before it defines");
      }
      location.offset += kMessageFieldBytes;
      location.size = length - kMessageFieldBytes;
      if (location.chunk >= 0 && location.size <= kKeptMessageBytes && content.size() == length) {
        const std::span<const uint8_t> data = content.subspan(kMessageFieldBytes);
        location.chunk = kInMemory;
        location.offset = kept_.size();
        kept_.insert(kept_.end(), data.begin(), data.end());
      }
      ++topics_[c->second.topic].messages;
      messages_[c->second.topic].push_back(location);
    }
    return Status::Ok();
  }

  // The decompressed records of a chunk (the last one is kept).
  StatusOr<std::span<const uint8_t>> ChunkRecords(int64_t index) {
    if (cached_chunk_ != index) {
      const Chunk& c = chunks_[static_cast<size_t>(index)];
      const std::string& path = files_[c.file].path;
      StatusOr<std::vector<uint8_t>> compressed = ReadBytes(c.file, c.offset, c.compressed_size);
      if (!compressed.ok()) return compressed.status();
      StatusOr<std::vector<uint8_t>> records = Decompress(c, std::move(*compressed), path);
      if (!records.ok()) return records.status();
      if (c.crc != 0 && static_cast<uint32_t>(crc32(0, records->data(), static_cast<uInt>(records->size()))) != c.crc) {
        return DataLossError(path + ": the Chunk at byte " + std::to_string(c.offset) + " fails its CRC");
      }
      cached_ = std::move(*records);
      cached_chunk_ = index;
    }
    return std::span<const uint8_t>(cached_);
  }

  static StatusOr<std::vector<uint8_t>> Decompress(const Chunk& c, std::vector<uint8_t> compressed, const std::string& path) {
    const std::string where = path + ": the Chunk at byte " + std::to_string(c.offset);
    if (c.compression.empty()) {
      if (compressed.size() != c.uncompressed_size) return DataLossError(where + " is not its uncompressed size");
      return compressed;
    }
    // The output grows with what the data yields, up to the size the chunk says: a damaged size
    // field costs no memory the data does not fill.
    std::vector<uint8_t> out;
    if (c.compression == "zstd") {
      Status s = ZstdDecompress(compressed, &out, c.uncompressed_size);
      if (!s.ok()) return DataLossError(where + ": " + s.message());
      if (out.size() != c.uncompressed_size) return DataLossError(where + ": zstd: not the chunk's uncompressed size");
      return out;
    }
    if (c.compression == "lz4") {
      LZ4F_dctx* dctx = nullptr;
      if (LZ4F_isError(LZ4F_createDecompressionContext(&dctx, LZ4F_VERSION))) return InternalError("lz4: no context");
      constexpr size_t kStep = size_t{1} << 20;
      size_t in_at = 0, hint = 1;
      while (hint != 0 && in_at < compressed.size() && out.size() < c.uncompressed_size) {
        const size_t out_at = out.size();
        out.resize(std::min<uint64_t>(c.uncompressed_size, out_at + kStep));
        size_t in_size = compressed.size() - in_at, out_size = out.size() - out_at;
        hint = LZ4F_decompress(dctx, out.data() + out_at, &out_size, compressed.data() + in_at, &in_size, nullptr);
        out.resize(out_at + (LZ4F_isError(hint) ? 0 : out_size));
        if (LZ4F_isError(hint)) break;
        in_at += in_size;
        if (in_size == 0 && out_size == 0) break;
      }
      LZ4F_freeDecompressionContext(dctx);
      if (LZ4F_isError(hint) || hint != 0 || out.size() != c.uncompressed_size) {
        return DataLossError(where + ": lz4: " + (LZ4F_isError(hint) ? LZ4F_getErrorName(hint) : "ends early or another size"));
      }
      return out;
    }
    return UnimplementedError(where + ": compression '" + c.compression + "' is not read (zstd, lz4 and none are)");
  }

  // A message's bytes: a span into the cached chunk, or read into `loose`.
  StatusOr<std::span<const uint8_t>> DataOf(const Location& at, std::vector<uint8_t>* loose) {
    if (at.chunk == kInMemory) return std::span<const uint8_t>(kept_).subspan(at.offset, at.size);
    if (at.chunk < 0) {
      StatusOr<std::vector<uint8_t>> bytes = ReadBytes(at.file, at.offset, at.size);
      if (!bytes.ok()) return bytes.status();
      *loose = std::move(*bytes);
      return std::span<const uint8_t>(*loose);
    }
    StatusOr<std::span<const uint8_t>> records = ChunkRecords(at.chunk);
    if (!records.ok()) return records.status();
    return records->subspan(at.offset, at.size);
  }

  std::vector<File> files_;
  std::vector<uint64_t> file_bytes_;
  std::vector<Chunk> chunks_;
  std::map<uint16_t, std::string> schemas_;
  std::map<uint16_t, ChannelInfo> channels_;
  std::map<std::string, TopicInfo> topics_;
  std::map<std::string, std::vector<Location>> messages_;
  std::vector<uint8_t> kept_;
  int64_t cached_chunk_ = -1;
  std::vector<uint8_t> cached_;
};

}  // namespace

StatusOr<std::unique_ptr<Ros2Storage>> OpenMcapStorage(const std::vector<fs::path>& files) {
  return McapStorage::Open(files);
}

}  // namespace mapserver::readers

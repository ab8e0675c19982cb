#include "storage/ack_ledger.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdio>
#include <cstring>

namespace mapserver::storage {
namespace {

// Rewritten with one record per key beyond this (a robot streaming for a day appends ~1 M
// records of ~40 bytes).
constexpr uint64_t kCompactAboveBytes = uint64_t{4} << 20;
constexpr size_t kHeaderBytes = 8;
constexpr size_t kMaxPayloadBytes = 1 + 255 + 1 + 255 + 8;

std::array<uint32_t, 256> MakeCrcTable() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}

void AppendU32Le(uint32_t v, std::string* out) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xffu));
}
uint32_t ReadU32Le(const char* p) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(static_cast<unsigned char>(p[i])) << (8 * i);
  return v;
}

std::string EncodeRecord(const std::string& map_id, const std::string& robot_id, uint64_t seq) {
  std::string payload;
  payload.push_back(static_cast<char>(map_id.size()));
  payload += map_id;
  payload.push_back(static_cast<char>(robot_id.size()));
  payload += robot_id;
  for (int i = 7; i >= 0; --i) payload.push_back(static_cast<char>((seq >> (8 * i)) & 0xffu));
  std::string record;
  AppendU32Le(static_cast<uint32_t>(payload.size()), &record);
  AppendU32Le(Crc32(payload), &record);
  return record + payload;
}

// The entry of one payload; false when it is not well formed.
bool DecodePayload(std::string_view payload, AckLedger::Entry* out) {
  size_t at = 0;
  const auto read_id = [&](std::string* id) {
    if (at >= payload.size()) return false;
    const size_t n = static_cast<unsigned char>(payload[at++]);
    if (n == 0 || at + n > payload.size()) return false;
    *id = std::string(payload.substr(at, n));
    at += n;
    return true;
  };
  if (!read_id(&out->map_id) || !read_id(&out->robot_id) || at + 8 != payload.size()) return false;
  out->seq = 0;
  for (size_t i = 0; i < 8; ++i) out->seq = (out->seq << 8) | static_cast<unsigned char>(payload[at + i]);
  return true;
}

Status WriteAll(int fd, const std::string& bytes, const std::string& path) {
  size_t written = 0;
  while (written < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return UnavailableError("ack ledger " + path + ": cannot write: " + std::strerror(errno));
    written += static_cast<size_t>(n);
  }
  return Status::Ok();
}

}  // namespace

uint32_t Crc32(std::string_view bytes) {
  static const std::array<uint32_t, 256> kTable = MakeCrcTable();
  uint32_t c = 0xFFFFFFFFu;
  for (char ch : bytes) c = kTable[(c ^ static_cast<unsigned char>(ch)) & 0xffu] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

StatusOr<std::unique_ptr<AckLedger>> AckLedger::Open(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) return UnavailableError("ack ledger " + path + ": cannot open: " + std::strerror(errno));
  std::unique_ptr<AckLedger> ledger(new AckLedger(path, fd));
  MAPSERVER_RETURN_IF_ERROR(ledger->Load());
  return ledger;
}

AckLedger::~AckLedger() {
  if (fd_ >= 0) ::close(fd_);
}

Status AckLedger::Load() {
  std::string bytes;
  char buffer[1 << 16];
  if (::lseek(fd_, 0, SEEK_SET) < 0) return UnavailableError("ack ledger " + path_ + ": cannot seek: " + std::strerror(errno));
  while (true) {
    const ssize_t n = ::read(fd_, buffer, sizeof(buffer));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return UnavailableError("ack ledger " + path_ + ": cannot read: " + std::strerror(errno));
    if (n == 0) break;
    bytes.append(buffer, static_cast<size_t>(n));
  }
  size_t at = 0;
  while (at + kHeaderBytes <= bytes.size()) {
    const uint32_t length = ReadU32Le(bytes.data() + at);
    const uint32_t crc = ReadU32Le(bytes.data() + at + 4);
    if (length == 0 || length > kMaxPayloadBytes || at + kHeaderBytes + length > bytes.size()) break;
    const std::string_view payload(bytes.data() + at + kHeaderBytes, length);
    Entry entry;
    if (Crc32(payload) != crc || !DecodePayload(payload, &entry)) break;
    last_[{entry.map_id, entry.robot_id}] = entry.seq;
    at += kHeaderBytes + length;
  }
  dropped_tail_bytes_ = bytes.size() - at;
  // Appends continue after the last good record: a torn tail is overwritten.
  if (dropped_tail_bytes_ > 0 && ::ftruncate(fd_, static_cast<off_t>(at)) != 0) {
    return UnavailableError("ack ledger " + path_ + ": cannot cut its torn tail: " + std::strerror(errno));
  }
  if (::lseek(fd_, static_cast<off_t>(at), SEEK_SET) < 0) {
    return UnavailableError("ack ledger " + path_ + ": cannot seek: " + std::strerror(errno));
  }
  file_bytes_ = at;
  return Status::Ok();
}

std::map<AckLedger::Key, uint64_t> AckLedger::Snapshot() const {
  std::lock_guard lock(mutex_);
  return last_;
}

Status AckLedger::AppendLocked(const std::string& bytes) {
  MAPSERVER_RETURN_IF_ERROR(WriteAll(fd_, bytes, path_));
  if (::fdatasync(fd_) != 0) return UnavailableError("ack ledger " + path_ + ": cannot sync: " + std::strerror(errno));
  file_bytes_ += bytes.size();
  return Status::Ok();
}

Status AckLedger::Record(const std::vector<Entry>& entries) {
  if (entries.empty()) return Status::Ok();
  std::string bytes;
  for (const Entry& e : entries) {
    if (e.map_id.empty() || e.map_id.size() > 255 || e.robot_id.empty() || e.robot_id.size() > 255) {
      return InvalidArgumentError("ack ledger: map and robot ids must have 1 to 255 bytes");
    }
    bytes += EncodeRecord(e.map_id, e.robot_id, e.seq);
  }
  std::lock_guard lock(mutex_);
  MAPSERVER_RETURN_IF_ERROR(AppendLocked(bytes));
  for (const Entry& e : entries) last_[{e.map_id, e.robot_id}] = e.seq;
  if (file_bytes_ > kCompactAboveBytes) return CompactLocked();
  return Status::Ok();
}

Status AckLedger::ForgetMap(std::string_view map_id) {
  std::lock_guard lock(mutex_);
  bool any = false;
  for (auto it = last_.begin(); it != last_.end();) {
    if (it->first.first == map_id) {
      it = last_.erase(it);
      any = true;
    } else {
      ++it;
    }
  }
  return any ? CompactLocked() : Status::Ok();
}

Status AckLedger::CompactLocked() {
  std::string bytes;
  for (const auto& [key, seq] : last_) bytes += EncodeRecord(key.first, key.second, seq);
  const std::string temp = path_ + ".tmp";
  const int fd = ::open(temp.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return UnavailableError("ack ledger " + temp + ": cannot create: " + std::strerror(errno));
  Status written = WriteAll(fd, bytes, temp);
  if (written.ok() && ::fsync(fd) != 0) written = UnavailableError("ack ledger " + temp + ": cannot sync: " + std::strerror(errno));
  if (!written.ok()) {
    ::close(fd);
    return written;
  }
  if (std::rename(temp.c_str(), path_.c_str()) != 0) {
    ::close(fd);
    return UnavailableError("ack ledger " + path_ + ": cannot replace: " + std::strerror(errno));
  }
  // The folder entry of the new file, durably.
  const std::string folder = path_.find('/') == std::string::npos ? "." : path_.substr(0, path_.rfind('/'));
  if (const int dir = ::open(folder.empty() ? "/" : folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC); dir >= 0) {
    ::fsync(dir);
    ::close(dir);
  }
  ::close(fd_);
  fd_ = fd;
  if (::lseek(fd_, 0, SEEK_END) < 0) return UnavailableError("ack ledger " + path_ + ": cannot seek: " + std::strerror(errno));
  file_bytes_ = bytes.size();
  return Status::Ok();
}

}  // namespace mapserver::storage

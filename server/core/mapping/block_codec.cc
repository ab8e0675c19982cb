#include "server/core/mapping/block_codec.h"

#include <array>
#include <bit>
#include <cmath>
#include <cstdio>
#include <vector>

namespace mapserver::mapping {

// Reads and rebuilds Block's private state for the codec (declared a friend in block.h).
struct BlockCodecAccess {
  static const std::array<uint64_t, kBitmapWords>& Known(const Block& b) { return b.known_; }
  static bool SlotIsRich(const Block& b, size_t rank) { return b.slots_[rank].is_rich(); }
  static const CompactCell& SlotCompact(const Block& b, size_t rank) { return b.slots_[rank].compact; }
  static const RichCell& SlotRich(const Block& b, size_t rank) {
    return b.rich_[b.slots_[rank].rich_index()];
  }
  static void SetHeader(Block& b, uint64_t version, uint32_t last_scan,
                        const std::array<uint64_t, kBitmapWords>& known) {
    b.version_ = version;
    b.last_scan_ = last_scan;
    b.known_ = known;
    b.slots_.clear();
    b.rich_.clear();
    b.free_rich_.clear();
  }
  static void AppendCompact(Block& b, const CompactCell& c) { b.slots_.push_back(Block::Slot{c}); }
  static void RebuildRichOrder(Block& b, const MapConfig& config) { b.RebuildRichOrder(config); }
  static void AppendRich(Block& b, RichCell&& r) {
    b.rich_.push_back(std::move(r));
    b.slots_.push_back(Block::Slot::Rich(static_cast<uint32_t>(b.rich_.size() - 1)));
  }
};

namespace {

constexpr uint8_t kTagCompact = 0;
constexpr uint8_t kTagRich = 1;
constexpr uint16_t kRichMarker = 0xFFFF;  // Block's slot marker; never a compact cell's scans
constexpr size_t kHeaderBytes = 1 + 3 * 4 + 8 + 4 + kBitmapWords * 8 + 4;
constexpr size_t kChecksumBytes = 4;

// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320), table-driven eight bytes at a time
// (slicing-by-8: kCrcTables[k][b] is the CRC of byte b followed by k zero bytes).
constexpr std::array<std::array<uint32_t, 256>, 8> MakeCrcTables() {
  std::array<std::array<uint32_t, 256>, 8> t{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    t[0][i] = c;
  }
  for (uint32_t i = 0; i < 256; ++i) {
    for (size_t k = 1; k < 8; ++k) t[k][i] = t[0][t[k - 1][i] & 0xFFu] ^ (t[k - 1][i] >> 8);
  }
  return t;
}
constexpr std::array<std::array<uint32_t, 256>, 8> kCrcTables = MakeCrcTables();

uint32_t Crc32(std::string_view bytes) {
  uint32_t c = 0xFFFFFFFFu;
  const auto* p = reinterpret_cast<const uint8_t*>(bytes.data());
  size_t n = bytes.size();
  for (; n >= 8; n -= 8, p += 8) {
    const uint32_t lo = c ^ (uint32_t{p[0]} | uint32_t{p[1]} << 8 | uint32_t{p[2]} << 16 | uint32_t{p[3]} << 24);
    c = kCrcTables[7][lo & 0xFFu] ^ kCrcTables[6][(lo >> 8) & 0xFFu] ^ kCrcTables[5][(lo >> 16) & 0xFFu] ^
        kCrcTables[4][lo >> 24] ^ kCrcTables[3][p[4]] ^ kCrcTables[2][p[5]] ^ kCrcTables[1][p[6]] ^
        kCrcTables[0][p[7]];
  }
  for (; n > 0; --n, ++p) c = kCrcTables[0][(c ^ *p) & 0xFFu] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

// Little-endian writes, a whole value at a time.
class Writer {
 public:
  explicit Writer(std::string& out) : out_(out) {}
  template <typename U>
  void Unsigned(U v) {
    char bytes[sizeof(U)];
    for (size_t i = 0; i < sizeof(U); ++i) bytes[i] = static_cast<char>((v >> (8 * i)) & 0xFFu);
    out_.append(bytes, sizeof(U));
  }
  void I32(int32_t v) { Unsigned(static_cast<uint32_t>(v)); }
  void F32(float v) { Unsigned(std::bit_cast<uint32_t>(v)); }
  void F64(double v) { Unsigned(std::bit_cast<uint64_t>(v)); }

 private:
  std::string& out_;
};

// Bounds-checked little-endian reads; the first failure is kept with its byte offset.
class Reader {
 public:
  explicit Reader(std::string_view in) : in_(in) {}
  template <typename U>
  bool Unsigned(U& v, const char* what) {
    if (in_.size() - pos_ < sizeof(U)) return Fail(what, sizeof(U));
    v = 0;
    for (size_t i = 0; i < sizeof(U); ++i) {
      v = static_cast<U>(v | (static_cast<U>(static_cast<uint8_t>(in_[pos_ + i])) << (8 * i)));
    }
    pos_ += sizeof(U);
    return true;
  }
  bool I32(int32_t& v, const char* what) {
    uint32_t u = 0;
    if (!Unsigned(u, what)) return false;
    v = static_cast<int32_t>(u);
    return true;
  }
  bool F32(float& v, const char* what) {
    uint32_t u = 0;
    if (!Unsigned(u, what)) return false;
    v = std::bit_cast<float>(u);
    return true;
  }
  bool F64(double& v, const char* what) {
    uint64_t u = 0;
    if (!Unsigned(u, what)) return false;
    v = std::bit_cast<double>(u);
    return true;
  }
  size_t pos() const { return pos_; }
  size_t remaining() const { return in_.size() - pos_; }
  const Status& status() const { return status_; }
  bool Corrupt(const std::string& what, size_t at) {
    status_ = DataLossError("block codec: " + what + " at byte " + std::to_string(at));
    return false;
  }

 private:
  bool Fail(const char* what, size_t need) {
    status_ = DataLossError("block codec: truncated at byte " + std::to_string(pos_) + " reading " +
                            what + " (" + std::to_string(need) + " bytes needed, " +
                            std::to_string(in_.size() - pos_) + " left)");
    return false;
  }
  std::string_view in_;
  size_t pos_ = 0;
  Status status_;
};

void EncodeRich(Writer& w, const RichCell& r) {
  const OlderSummary& older = r.older();
  w.Unsigned(older.count);
  for (double s : older.sum_z) w.F64(s);
  w.F64(older.sum_entropy);
  const CellTotals& t = r.totals();
  w.F32(t.hits);
  w.F32(t.misses);
  w.F32(t.static_weight);
  w.F32(t.length_m);
  w.Unsigned(r.last_break_scan());
  const auto window = r.window();
  const auto side = r.window_side();
  w.Unsigned(static_cast<uint8_t>(window.size()));
  for (const MergedMeasurement& m : window) {
    for (float z : m.z) w.F32(z);
    w.F32(m.entropy);
  }
  for (const ScanSide& s : side) {
    w.F32(s.hits);
    w.F32(s.misses);
    w.F32(s.static_weight);
    w.F32(s.length_m);
    w.Unsigned(s.scan);
  }
}

// The floats and doubles of a cell are counts, weights, lengths and probabilities, which the
// encoder only ever writes finite and >= 0, and entropies, finite (a histogram bin rounded just
// above 1 gives a slightly negative one). Anything else is corruption that the cell updates must
// never see: a negative miss count reached a cast to uint16_t when the cell was compacted, and an
// infinite one would never stop halving (found by tests/fuzz/block_codec_fuzzer).
bool CheckValue(Reader& r, double v, bool non_negative, const char* what, size_t at) {
  if (std::isfinite(v) && (!non_negative || v >= 0.0)) return true;
  char text[32];
  std::snprintf(text, sizeof text, "%g", v);
  return r.Corrupt(std::string(what) + " is " + text + ", expected a finite value" +
                       (non_negative ? " >= 0" : ""),
                   at);
}
bool CheckAmount(Reader& r, double v, const char* what, size_t at) { return CheckValue(r, v, true, what, at); }
bool CheckEntropy(Reader& r, double v, const char* what, size_t at) { return CheckValue(r, v, false, what, at); }

// CheckAmount for `n` consecutive floats starting at byte `at`.
bool CheckAmounts(Reader& r, const float* v, size_t n, const char* what, size_t at) {
  for (size_t i = 0; i < n; ++i) {
    if (!CheckAmount(r, static_cast<double>(v[i]), what, at + 4 * i)) return false;
  }
  return true;
}

bool DecodeRich(Reader& r, const MapConfig& config, RichCell& out) {
  OlderSummary older;
  CellTotals t;
  uint32_t last_break = 0;
  uint8_t n = 0;
  bool ok = r.Unsigned(older.count, "rich older.count");
  const size_t older_at = r.pos();
  for (double& s : older.sum_z) ok = ok && r.F64(s, "rich older.sum_z");
  ok = ok && r.F64(older.sum_entropy, "rich older.sum_entropy");
  const size_t totals_at = r.pos();
  ok = ok && r.F32(t.hits, "rich totals") && r.F32(t.misses, "rich totals") &&
       r.F32(t.static_weight, "rich totals") && r.F32(t.length_m, "rich totals") &&
       r.Unsigned(last_break, "rich last_break_scan");
  const size_t n_at = r.pos();
  ok = ok && r.Unsigned(n, "rich window size");
  if (!ok) return false;
  for (size_t i = 0; i < older.sum_z.size(); ++i) {
    if (!CheckAmount(r, older.sum_z[i], "rich older.sum_z", older_at + 8 * i)) return false;
  }
  if (!CheckEntropy(r, older.sum_entropy, "rich older.sum_entropy", older_at + 32)) return false;
  const float totals[] = {t.hits, t.misses, t.static_weight, t.length_m};
  if (!CheckAmounts(r, totals, 4, "rich totals", totals_at)) return false;
  if (n == 0) return r.Corrupt("rich cell with an empty window", n_at);
  if (n > config.break_window) {
    return r.Corrupt("rich window of " + std::to_string(n) + " exceeds break_window " +
                         std::to_string(config.break_window),
                     n_at);
  }
  std::vector<MergedMeasurement> window(n);
  std::vector<ScanSide> side(n);
  const size_t window_at = r.pos();
  for (MergedMeasurement& m : window) {
    for (float& z : m.z) ok = ok && r.F32(z, "rich window histogram");
    ok = ok && r.F32(m.entropy, "rich window entropy");
  }
  const size_t side_at = r.pos();
  for (ScanSide& s : side) {
    ok = ok && r.F32(s.hits, "rich side") && r.F32(s.misses, "rich side") &&
         r.F32(s.static_weight, "rich side") && r.F32(s.length_m, "rich side") &&
         r.Unsigned(s.scan, "rich side scan");
  }
  if (!ok) return false;
  constexpr size_t kEntryBytes = 5 * 4;  // four floats and a fifth value, window and side alike
  for (size_t k = 0; k < n; ++k) {
    const MergedMeasurement& m = window[k];
    const ScanSide& s = side[k];
    const float values[] = {s.hits, s.misses, s.static_weight, s.length_m};
    if (!CheckAmounts(r, m.z.data(), m.z.size(), "rich window histogram", window_at + k * kEntryBytes) ||
        !CheckEntropy(r, static_cast<double>(m.entropy), "rich window entropy", window_at + k * kEntryBytes + 16) ||
        !CheckAmounts(r, values, 4, "rich side", side_at + k * kEntryBytes)) {
      return false;
    }
  }
  out = RichCell::Restore(older, t, last_break, window, side);
  return true;
}

Status CheckChecksum(std::string_view bytes) {
  if (bytes.size() < kHeaderBytes + kChecksumBytes) {
    return DataLossError("block codec: truncated at byte " + std::to_string(bytes.size()) + " (at least " +
                         std::to_string(kHeaderBytes + kChecksumBytes) + " bytes needed)");
  }
  const size_t body = bytes.size() - kChecksumBytes;
  Reader tail(bytes.substr(body));
  uint32_t stored = 0;
  (void)tail.Unsigned(stored, "checksum");
  const uint32_t actual = Crc32(bytes.substr(0, body));
  if (stored != actual) {
    return DataLossError("block codec: checksum mismatch over bytes [0, " + std::to_string(body) +
                         ") (checksum at byte " + std::to_string(body) + ")");
  }
  return Status::Ok();
}

bool ReadHeader(Reader& r, BlockHeader& h, std::array<uint64_t, kBitmapWords>& known, uint32_t& count) {
  uint8_t format = 0;
  if (!r.Unsigned(format, "format")) return false;
  if (format != kBlockFormatV1) return r.Corrupt("unknown format " + std::to_string(format), 0);
  bool ok = r.I32(h.coord.x, "bx") && r.I32(h.coord.y, "by") && r.I32(h.coord.z, "bz") &&
            r.Unsigned(h.version, "version") && r.Unsigned(h.last_scan, "last_scan");
  if (ok && !BlockCoordInKeyRange(h.coord)) return r.Corrupt("block coordinates out of key range", 1);
  for (uint64_t& w : known) ok = ok && r.Unsigned(w, "known bitmap");
  const size_t count_at = r.pos();
  ok = ok && r.Unsigned(count, "known_count");
  if (!ok) return false;
  uint32_t popcount = 0;
  for (uint64_t w : known) popcount += static_cast<uint32_t>(std::popcount(w));
  if (popcount != count) {
    return r.Corrupt("known_count " + std::to_string(count) + " differs from the bitmap's " +
                         std::to_string(popcount),
                     count_at);
  }
  return true;
}

}  // namespace

std::string EncodeBlock(const Block& block) {
  std::string out;
  out.reserve(kHeaderBytes + block.known_cells() * 9 + block.rich_cells() * 128 + kChecksumBytes);
  Writer w(out);
  w.Unsigned(kBlockFormatV1);
  w.I32(block.coord().x);
  w.I32(block.coord().y);
  w.I32(block.coord().z);
  w.Unsigned(block.version());
  w.Unsigned(block.last_scan());
  for (uint64_t word : BlockCodecAccess::Known(block)) w.Unsigned(word);
  w.Unsigned(static_cast<uint32_t>(block.known_cells()));
  for (size_t rank = 0; rank < block.known_cells(); ++rank) {
    if (BlockCodecAccess::SlotIsRich(block, rank)) {
      w.Unsigned(kTagRich);
      EncodeRich(w, BlockCodecAccess::SlotRich(block, rank));
    } else {
      const CompactCell& c = BlockCodecAccess::SlotCompact(block, rank);
      w.Unsigned(kTagCompact);
      w.F32(c.length_m);
      w.Unsigned(c.misses);
      w.Unsigned(c.scans);
    }
  }
  w.Unsigned(Crc32(out));
  return out;
}

StatusOr<BlockHeader> DecodeBlockHeader(std::string_view bytes) {
  MAPSERVER_RETURN_IF_ERROR(CheckChecksum(bytes));
  Reader r(bytes.substr(0, bytes.size() - kChecksumBytes));
  BlockHeader h;
  std::array<uint64_t, kBitmapWords> known{};
  uint32_t count = 0;
  if (!ReadHeader(r, h, known, count)) return r.status();
  return h;
}

StatusOr<std::unique_ptr<Block>> DecodeBlock(std::string_view bytes, const MapConfig& config) {
  MAPSERVER_RETURN_IF_ERROR(CheckChecksum(bytes));
  Reader r(bytes.substr(0, bytes.size() - kChecksumBytes));
  BlockHeader h;
  std::array<uint64_t, kBitmapWords> known{};
  uint32_t count = 0;
  if (!ReadHeader(r, h, known, count)) return r.status();
  auto block = std::make_unique<Block>(h.coord);
  BlockCodecAccess::SetHeader(*block, h.version, h.last_scan, known);
  for (uint32_t i = 0; i < count; ++i) {
    const size_t tag_at = r.pos();
    uint8_t tag = 0;
    if (!r.Unsigned(tag, "cell tag")) return r.status();
    if (tag == kTagCompact) {
      CompactCell c;
      if (!r.F32(c.length_m, "compact length_m") || !r.Unsigned(c.misses, "compact misses") ||
          !r.Unsigned(c.scans, "compact scans")) {
        return r.status();
      }
      if (c.scans == kRichMarker) {
        r.Corrupt("compact cell with the rich marker as its scan count", tag_at + 7);
        return r.status();
      }
      if (!CheckAmount(r, static_cast<double>(c.length_m), "compact length_m", tag_at + 1)) return r.status();
      BlockCodecAccess::AppendCompact(*block, c);
    } else if (tag == kTagRich) {
      RichCell rich;
      if (!DecodeRich(r, config, rich)) return r.status();
      BlockCodecAccess::AppendRich(*block, std::move(rich));
    } else {
      r.Corrupt("unknown cell tag " + std::to_string(tag), tag_at);
      return r.status();
    }
  }
  if (r.remaining() != 0) {
    r.Corrupt(std::to_string(r.remaining()) + " trailing bytes", r.pos());
    return r.status();
  }
  BlockCodecAccess::RebuildRichOrder(*block, config);
  return block;
}

}  // namespace mapserver::mapping

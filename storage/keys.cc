#include "storage/keys.h"

#include <array>

namespace mapserver::storage {
namespace {

constexpr int kAxisBits = 21;
constexpr int kCodeBits = 3 * kAxisBits;

// Bits of one axis: index r mod 3 (r = 0: z, 1: y, 2: x).
constexpr uint64_t AxisMask(int r) {
  uint64_t m = 0;
  for (int i = r; i < kCodeBits; i += 3) m |= uint64_t{1} << i;
  return m;
}
constexpr std::array<uint64_t, 3> kAxisMasks = {AxisMask(0), AxisMask(1), AxisMask(2)};

uint64_t Spread(uint32_t v) {  // bit i of v -> bit 3i
  uint64_t out = 0;
  for (int i = 0; i < kAxisBits; ++i) out |= static_cast<uint64_t>((v >> i) & 1u) << (3 * i);
  return out;
}
uint32_t Gather(uint64_t code) {  // bit 3i -> bit i
  uint32_t out = 0;
  for (int i = 0; i < kAxisBits; ++i) out |= static_cast<uint32_t>((code >> (3 * i)) & 1u) << i;
  return out;
}
uint32_t Biased(int32_t v) { return static_cast<uint32_t>(v + kBlockPosLimit); }
int32_t Unbiased(uint32_t v) { return static_cast<int32_t>(v) - kBlockPosLimit; }

// Same-axis bits of `code` strictly below `bit`.
uint64_t AxisBelow(int bit) { return kAxisMasks[static_cast<size_t>(bit % 3)] & ((uint64_t{1} << bit) - 1); }
// The code with `bit` set and that axis' lower bits cleared ("1000...").
uint64_t LoadOnes(uint64_t code, int bit) { return (code | (uint64_t{1} << bit)) & ~AxisBelow(bit); }
// The code with `bit` cleared and that axis' lower bits set ("0111...").
uint64_t LoadZeros(uint64_t code, int bit) { return (code & ~(uint64_t{1} << bit)) | AxisBelow(bit); }

}  // namespace

Status ValidateId(std::string_view what, std::string_view id) {
  if (id.empty() || id.size() > 255) {
    return InvalidArgumentError(std::string(what) + ": must be 1 to 255 bytes, got " +
                                std::to_string(id.size()));
  }
  return Status::Ok();
}

Status ValidateBlockPos(const BlockPos& p) {
  auto ok = [](int32_t v) { return v >= -kBlockPosLimit && v < kBlockPosLimit; };
  if (!ok(p.x) || !ok(p.y) || !ok(p.z)) {
    return InvalidArgumentError("block " + ToString(p) + ": coordinates must be in [-2^20, 2^20)");
  }
  return Status::Ok();
}

Status ValidateBlockBox(const BlockBox& box) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(box.min));
  MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(box.max));
  if (box.min.x > box.max.x || box.min.y > box.max.y || box.min.z > box.max.z) {
    return InvalidArgumentError("block box: min " + ToString(box.min) + " exceeds max " + ToString(box.max));
  }
  return Status::Ok();
}

std::string ToString(const BlockPos& p) {
  std::string out = "(";
  out += std::to_string(p.x);
  out += ", ";
  out += std::to_string(p.y);
  out += ", ";
  out += std::to_string(p.z);
  out += ")";
  return out;
}

Status CheckBlockWrite(std::string_view map_id, const BlockWrite& w, std::optional<uint64_t> stored) {
  const uint64_t stored_version = stored.value_or(0);
  if (w.expected_version.has_value() && *w.expected_version != stored_version) {
    return Status(StatusCode::kAborted,
                  "map '" + std::string(map_id) + "' block " + ToString(w.pos) + ": expected version " +
                      std::to_string(*w.expected_version) + ", stored " +
                      (stored ? std::to_string(*stored) : std::string("none")));
  }
  if (stored.has_value() && w.version < *stored) {
    return FailedPreconditionError("map '" + std::string(map_id) + "' block " + ToString(w.pos) +
                                   ": stale write of version " + std::to_string(w.version) +
                                   " below stored version " + std::to_string(*stored));
  }
  return Status::Ok();
}

Status CheckCounters(std::string_view map_id, const MapCounters& next, const MapCounters& stored) {
  if (next.version < stored.version || next.applied < stored.applied || next.scans < stored.scans) {
    return FailedPreconditionError(
        "map '" + std::string(map_id) + "': counters (scans " + std::to_string(next.scans) + ", version " +
        std::to_string(next.version) + ", applied " + std::to_string(next.applied) +
        ") are behind the stored ones (scans " + std::to_string(stored.scans) + ", version " +
        std::to_string(stored.version) + ", applied " + std::to_string(stored.applied) + ")");
  }
  return Status::Ok();
}

void AppendId(std::string& out, std::string_view id) {
  out.push_back(static_cast<char>(static_cast<uint8_t>(id.size())));
  out.append(id);
}

std::string MapPrefix(std::string_view map_id) {
  std::string out;
  AppendId(out, map_id);
  return out;
}

void AppendBigEndian64(std::string& out, uint64_t v) {
  for (int i = 7; i >= 0; --i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xFFu));
}

std::optional<uint64_t> ReadBigEndian64(std::string_view in, size_t at) {
  if (at > in.size() || in.size() - at < 8) return std::nullopt;
  uint64_t v = 0;
  for (size_t i = 0; i < 8; ++i) v = (v << 8) | static_cast<uint8_t>(in[at + i]);
  return v;
}

uint64_t MortonOf(const BlockPos& p) {
  return (Spread(Biased(p.x)) << 2) | (Spread(Biased(p.y)) << 1) | Spread(Biased(p.z));
}

BlockPos PosOfMorton(uint64_t code) {
  return {Unbiased(Gather(code >> 2)), Unbiased(Gather(code >> 1)), Unbiased(Gather(code))};
}

std::optional<uint64_t> NextMortonInBox(uint64_t code, const BlockBox& box) {
  uint64_t zmin = MortonOf(box.min);
  uint64_t zmax = MortonOf(box.max);
  if (code < zmin) return zmin;
  if (code >= zmax) return std::nullopt;
  std::optional<uint64_t> bigmin;
  for (int bit = kCodeBits - 1; bit >= 0; --bit) {
    const uint64_t m = uint64_t{1} << bit;
    const bool z = (code & m) != 0, lo = (zmin & m) != 0, hi = (zmax & m) != 0;
    if (!z && !lo && hi) {
      bigmin = LoadOnes(zmin, bit);  // the upper half's smallest in-box code
      zmax = LoadZeros(zmax, bit);   // keep searching the lower half
    } else if (!z && lo && hi) {
      return zmin;  // the whole remaining box is above `code`
    } else if (z && !lo && !hi) {
      return bigmin;  // the remaining box is below `code`
    } else if (z && !lo && hi) {
      zmin = LoadOnes(zmin, bit);  // continue in the upper half
    } else if (lo && !hi) {
      return bigmin;  // cannot happen for a valid box; stop safely
    }
  }
  return bigmin;
}

std::string PrefixSuccessor(std::string prefix) {
  while (!prefix.empty() && static_cast<uint8_t>(prefix.back()) == 0xFFu) prefix.pop_back();
  if (prefix.empty()) return prefix;
  prefix.back() = static_cast<char>(static_cast<uint8_t>(prefix.back()) + 1);
  return prefix;
}

}  // namespace mapserver::storage

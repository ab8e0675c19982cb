// Fuzz target: the bytes of one stored map block (block_codec.h, format v1) as recovery reads
// them -> DecodeBlockHeader, DecodeBlock and MultiClassMap::RestoreBlock, then the restored
// cells are read and a scan is integrated into them.
//
// The first input byte is the fuzzer's, the rest is the block:
//   bit 0 set: the last four bytes are replaced by the CRC-32 of the others, so that mutations
//              reach the decoder behind the checksum (clear: the bytes as they are, which tests
//              the checksum itself);
//   bits 1-2:  the map config the block is decoded under (kConfigs).
// Properties beyond "no crash": errors are DATA_LOSS; the header and the full decode agree; a
// decoded block encodes back to the same bytes; restoring it under another coordinate fails.
#include <zlib.h>

#include <array>
#include <string>

#include "server/core/mapping/block_codec.h"
#include "server/core/mapping/multi_class_map.h"
#include "tests/fuzz/fuzz_check.h"

namespace mapserver::fuzz {
namespace {

using mapping::Block;
using mapping::BlockCoord;

mapping::MapConfig Config(int variant) {
  mapping::MapConfig c;  // 0: the engine's defaults
  if (variant == 1) c.mode = mapping::MapMode::kStaticOnly;
  if (variant == 2) c.break_window = 4;  // shorter than the windows of the seeds
  if (variant == 3) c.reflectance = mapping::ReflectanceMethod::kDecayRate;
  return c;
}

std::string WithChecksum(std::string_view bytes) {
  std::string out(bytes);
  if (out.size() < 4) return out;
  const auto crc = static_cast<uint32_t>(
      crc32(0L, reinterpret_cast<const Bytef*>(out.data()), static_cast<uInt>(out.size() - 4)));
  for (size_t i = 0; i < 4; ++i) out[out.size() - 4 + i] = static_cast<char>((crc >> (8 * i)) & 0xFFu);
  return out;
}

// Rays from the block's centre: 26 that leave the block towards its neighbours (every cell
// they cross gets misses only, which is what compacts a rich cell again) and 4 that end inside
// it (hits). Synthetic geometry; the cells it updates are the decoded ones.
void IntegrateInto(mapping::MultiClassMap& map, const BlockCoord& coord) {
  const float side_m = static_cast<float>(map.config().voxel_size_m) * mapping::kBlockSide;
  Transform3d T_map_sensor = Transform3d::Identity();
  T_map_sensor.translation() =
      Eigen::Vector3d(coord.x + 0.5, coord.y + 0.5, coord.z + 0.5) * static_cast<double>(side_m);
  std::vector<PointXYZI> points;
  for (int dx = -1; dx <= 1; ++dx) {
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dz = -1; dz <= 1; ++dz) {
        if (dx == 0 && dy == 0 && dz == 0) continue;
        // Slightly off the diagonals, so that the rays do not run along cell edges.
        points.push_back({(static_cast<float>(dx) + 0.07f) * side_m, (static_cast<float>(dy) + 0.03f) * side_m,
                          (static_cast<float>(dz) + 0.05f) * side_m, 0.5f});
      }
    }
  }
  for (float sx : {-1.f, 1.f}) {
    for (float sy : {-1.f, 1.f}) points.push_back({sx * 0.45f * side_m, sy * 0.4f * side_m, 0.2f * side_m, 0.5f});
  }
  const std::vector<DynamicProbabilities> probabilities(points.size(),
                                                        DynamicProbabilities::Normalized(0.6f, 0.3f, 0.1f));
  mapping::ScanInput input;
  input.points_sensor = points;
  input.probabilities = probabilities;
  input.T_map_sensor = T_map_sensor;
  (void)map.Integrate(input);
}

void CheckDecoded(std::string_view bytes, const Block& block, const mapping::MapConfig& config) {
  StatusOr<mapping::BlockHeader> header = mapping::DecodeBlockHeader(bytes);
  Require(header.ok(), "a decodable block has a decodable header");
  Require(header->coord == block.coord() && header->version == block.version() &&
              header->last_scan == block.last_scan(),
          "header and block agree");
  Require(mapping::EncodeBlock(block) == bytes, "EncodeBlock(DecodeBlock(b)) == b");
  size_t cells = 0;
  block.ForEachCell(config, [&](uint32_t local, const mapping::CellEstimate&) {
    Require(block.Knows(local), "visited cells are known");
    ++cells;
  });
  Require(cells == block.known_cells(), "every known cell visited once");

  auto map = mapping::MultiClassMap::Create(config);
  Require(map.ok(), "map of a valid config");
  Require((*map)->RestoreBlock(block.coord(), bytes).ok(), "RestoreBlock of decodable bytes");
  BlockCoord other = block.coord();
  other.x = other.x == 0 ? 1 : 0;
  const Status wrong = (*map)->RestoreBlock(other, bytes);
  Require(wrong.code() == StatusCode::kDataLoss, "RestoreBlock under another coordinate");
  for (uint32_t local = 0; local < static_cast<uint32_t>(mapping::kBlockCells); local += 37) {
    (void)(*map)->ReadCell(mapping::CellOfLocal(block.coord(), local));
  }
  // Commits skip blocks at or above the map's version (replay); put the map just below.
  if (block.version() < (uint64_t{1} << 62)) {
    (*map)->RestoreCounters(block.last_scan(), block.version());
    IntegrateInto(**map, block.coord());
  }
}

}  // namespace
}  // namespace mapserver::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapserver;
  if (size == 0) return 0;
  static const std::array<mapping::MapConfig, 4> configs = {fuzz::Config(0), fuzz::Config(1), fuzz::Config(2),
                                                            fuzz::Config(3)};
  const mapping::MapConfig& config = configs[(data[0] >> 1) & 3];
  const std::string_view raw = fuzz::AsBytes(data + 1, size - 1);
  const std::string bytes = (data[0] & 1) != 0 ? fuzz::WithChecksum(raw) : std::string(raw);
  StatusOr<mapping::BlockHeader> header = mapping::DecodeBlockHeader(bytes);
  if (!header.ok()) fuzz::RequireDocumentedError(header.status(), {StatusCode::kDataLoss}, "DecodeBlockHeader");
  StatusOr<std::unique_ptr<mapping::Block>> block = mapping::DecodeBlock(bytes, config);
  if (!block.ok()) {
    fuzz::RequireDocumentedError(block.status(), {StatusCode::kDataLoss}, "DecodeBlock");
    return 0;
  }
  fuzz::CheckDecoded(bytes, **block, config);
  return 0;
}

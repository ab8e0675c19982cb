// Export of a MultiClassMap to files other tools read: OctoMap binary (.bt) and full (.ot) trees,
// for the OctoMap library and octovis, and a binary PLY point cloud of the occupied cells with
// their whole estimate (reflectance, type probabilities, break scan, counts).
//
// Cell (i,j,k) of the map becomes the OctoMap leaf of key (i,j,k) + 2^15 at full depth, so the
// tree has the map's voxel size and its leaf centres are the map's cell centres, in the map frame.
// A map with a cell farther than 2^15 cells from the origin on some axis cannot be written as a
// tree (OutOfRange).
//
// Thread-safety: the export reads the map through MultiClassMap::ForEachBlock, so it may run
// while scans are integrated; each block is read consistently, the map as a whole is not a
// snapshot (blocks read later may hold later scans).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "server/core/mapping/multi_class_map.h"
#include "common/status.h"

namespace mapserver::mapping {

enum class ExportFormat {
  // OcTree, binary (.bt): occupied / free only. Occupied leaves hold the clamping maximum
  // log-odds, free leaves the minimum; the tree is pruned.
  kOctomapBt,
  // ColorOcTree, full format (.ot): the same leaves as .bt with log-odds, and each occupied leaf
  // coloured by the most likely dynamic type of its cell (kStaticColor etc. below). Free leaves
  // have no colour. Pruned only where the eight children agree in occupancy and colour, so every
  // leaf keeps its cell's colour.
  kOctomapOt,
  // Binary little-endian PLY, one vertex per occupied cell in cell order (z, then y, then x):
  //   float x y z               cell centre, map frame [m]
  //   float reflectance         by the map's configured method
  //   float p_static p_movable p_moving   dynamic type probabilities (CellEstimate::types)
  //   float p_miss              miss bin of the mean merged histogram (eq. 7.10)
  //   uchar most_likely         DynamicType: 0 static, 1 movable, 2 moving
  //   uint last_break_scan      map scan index of the cell's last break (0: none)
  //   float hits misses         counts since the last break
  kPly,
};

// Colours of occupied leaves in .ot files (r, g, b).
struct ExportColor {
  uint8_t r, g, b;
};
inline constexpr ExportColor kStaticColor{170, 110, 100};  // grey-red, like brick and asphalt
inline constexpr ExportColor kMovableColor{40, 200, 40};   // green
inline constexpr ExportColor kMovingColor{40, 80, 255};    // blue

struct ExportOptions {
  // A known cell is occupied when its reflectance is at least this; must lie in [0, 1].
  float occupied_reflectance = 0.5f;
  // .bt/.ot: write known cells below the threshold as free (otherwise they are left unknown).
  // PLY holds occupied cells only.
  bool include_free = true;
};

// Writes the map in `format` to bytes (the whole file's content). Errors: InvalidArgument for a
// bad option or format, OutOfRange for a cell outside the OctoMap key range, Internal when
// OctoMap fails to write.
StatusOr<std::string> ExportMapToBytes(const MultiClassMap& map, ExportFormat format,
                                       const ExportOptions& options = {});

// Writes the map in `format` to the file at `path` (created or replaced). Errors are those of
// ExportMapToBytes and the file's own (Unavailable / PermissionDenied / NotFound), all naming
// `path`.
Status ExportMapToFile(const MultiClassMap& map, ExportFormat format, const std::string& path,
                       const ExportOptions& options = {});

// "bt", "ot" or "ply" (also with a leading '.', any case); nullopt for anything else.
std::optional<ExportFormat> ExportFormatFromName(std::string_view name);

// The file extension of a format, without the dot: "bt", "ot", "ply".
std::string_view ExportFormatName(ExportFormat format);

}  // namespace mapserver::mapping

#include "server/core/mapping/export.h"

#include <octomap/ColorOcTree.h>
#include <octomap/OcTree.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <sstream>
#include <tuple>
#include <vector>

namespace mapserver::mapping {
namespace {

// Offset between our cell index and OctoMap's key at full depth (OcTree's tree_max_val).
constexpr int32_t kKeyOffset = 1 << 15;

enum class TreeLeaf : uint8_t { kFree, kStatic, kMovable, kMoving };

struct TreeCell {
  CellIndex cell;
  TreeLeaf leaf;
};

TreeLeaf OccupiedLeaf(DynamicType t) {
  switch (t) {
    case DynamicType::kMovable: return TreeLeaf::kMovable;
    case DynamicType::kMoving: return TreeLeaf::kMoving;
    case DynamicType::kStatic: break;
  }
  return TreeLeaf::kStatic;
}

bool Occupied(const CellEstimate& e, const ExportOptions& options) {
  return e.reflectance >= options.occupied_reflectance;
}

Status ValidateOptions(const ExportOptions& options) {
  const float t = options.occupied_reflectance;
  if (!(t >= 0.f && t <= 1.f)) {
    return InvalidArgumentError("export: occupied_reflectance must lie in [0, 1], got " +
                                std::to_string(t));
  }
  return Status::Ok();
}

// Cells of the tree. Collected first so that block locks are held only while copying.
StatusOr<std::vector<TreeCell>> CollectTreeCells(const MultiClassMap& map,
                                                 const ExportOptions& options) {
  std::vector<TreeCell> cells;
  std::optional<CellIndex> out_of_range;
  MAPSERVER_RETURN_IF_ERROR(map.ForEachBlock([&](const Block& block) {
    block.ForEachCell(map.config(), [&](uint32_t local, const CellEstimate& e) {
      const bool occupied = Occupied(e, options);
      if (!occupied && !options.include_free) return;
      const CellIndex c = CellOfLocal(block.coord(), local);
      auto in_range = [](int32_t v) { return v >= -kKeyOffset && v < kKeyOffset; };
      if (!in_range(c.x) || !in_range(c.y) || !in_range(c.z)) {
        if (!out_of_range) out_of_range = c;
        return;
      }
      cells.push_back({c, occupied ? OccupiedLeaf(e.most_likely) : TreeLeaf::kFree});
    });
  }));
  if (out_of_range) {
    const CellIndex& c = *out_of_range;
    return OutOfRangeError("export: cell (" + std::to_string(c.x) + ", " + std::to_string(c.y) +
                           ", " + std::to_string(c.z) + ") lies outside the OctoMap key range (+-" +
                           std::to_string(kKeyOffset) + " cells per axis)");
  }
  return cells;
}

octomap::OcTreeKey KeyOf(const CellIndex& c) {
  return octomap::OcTreeKey(static_cast<octomap::key_type>(c.x + kKeyOffset),
                            static_cast<octomap::key_type>(c.y + kKeyOffset),
                            static_cast<octomap::key_type>(c.z + kKeyOffset));
}

// Sets every leaf to the clamping bound of its class (lazily: inner nodes are updated once).
template <typename Tree>
void SetLeaves(Tree& tree, const std::vector<TreeCell>& cells) {
  const float occupied = tree.getClampingThresMaxLog();
  const float free = tree.getClampingThresMinLog();
  for (const TreeCell& c : cells) {
    tree.setNodeValue(KeyOf(c.cell), c.leaf == TreeLeaf::kFree ? free : occupied,
                      /*lazy_eval=*/true);
  }
}

// ColorOcTree prunes on occupancy alone and gives the merged leaf the children's mean colour,
// which would blend a moving cell into its static neighbours. Here children merge only when
// their colours agree too.
class TypeColorOcTree : public octomap::ColorOcTree {
 public:
  using octomap::ColorOcTree::ColorOcTree;

  bool isNodeCollapsible(const octomap::ColorOcTreeNode* node) const override {
    if (!nodeChildExists(node, 0)) return false;
    const octomap::ColorOcTreeNode* first = getNodeChild(node, 0);
    if (nodeHasChildren(first)) return false;
    for (unsigned int i = 1; i < 8; ++i) {
      if (!nodeChildExists(node, i)) return false;
      const octomap::ColorOcTreeNode* child = getNodeChild(node, i);
      if (nodeHasChildren(child) || child->getValue() != first->getValue() ||
          !(child->getColor() == first->getColor())) {
        return false;
      }
    }
    return true;
  }
};

StatusOr<std::string> WriteBt(const MultiClassMap& map, const ExportOptions& options) {
  auto cells = CollectTreeCells(map, options);
  if (!cells.ok()) return cells.status();
  octomap::OcTree tree(map.config().voxel_size_m);
  SetLeaves(tree, *cells);
  tree.updateInnerOccupancy();
  tree.prune();
  std::ostringstream os;
  if (!tree.writeBinaryConst(os) || !os) return InternalError("export: OctoMap failed to write .bt");
  return std::move(os).str();
}

StatusOr<std::string> WriteOt(const MultiClassMap& map, const ExportOptions& options) {
  auto cells = CollectTreeCells(map, options);
  if (!cells.ok()) return cells.status();
  TypeColorOcTree tree(map.config().voxel_size_m);
  SetLeaves(tree, *cells);
  for (const TreeCell& c : *cells) {
    ExportColor color{};
    switch (c.leaf) {
      case TreeLeaf::kFree: continue;
      case TreeLeaf::kStatic: color = kStaticColor; break;
      case TreeLeaf::kMovable: color = kMovableColor; break;
      case TreeLeaf::kMoving: color = kMovingColor; break;
    }
    tree.setNodeColor(KeyOf(c.cell), color.r, color.g, color.b);
  }
  tree.updateInnerOccupancy();  // also gives inner nodes their children's mean colour
  tree.prune();
  std::ostringstream os;
  if (!tree.write(os) || !os) return InternalError("export: OctoMap failed to write .ot");
  return std::move(os).str();
}

void PutU32(std::string& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xFFu));
}
void PutF32(std::string& out, float v) { PutU32(out, std::bit_cast<uint32_t>(v)); }

struct PlyVertex {
  CellIndex cell;
  CellEstimate estimate;
};

StatusOr<std::string> WritePly(const MultiClassMap& map, const ExportOptions& options) {
  std::vector<PlyVertex> vertices;
  MAPSERVER_RETURN_IF_ERROR(map.ForEachBlock([&](const Block& block) {
    block.ForEachCell(map.config(), [&](uint32_t local, const CellEstimate& e) {
      if (Occupied(e, options)) vertices.push_back({CellOfLocal(block.coord(), local), e});
    });
  }));
  // Blocks come in hash order; sorting makes the file a function of the map alone.
  std::sort(vertices.begin(), vertices.end(), [](const PlyVertex& a, const PlyVertex& b) {
    return std::tie(a.cell.z, a.cell.y, a.cell.x) < std::tie(b.cell.z, b.cell.y, b.cell.x);
  });

  std::ostringstream header;
  header << "ply\nformat binary_little_endian 1.0\n"
         << "comment mapserver multi-class map, map frame, voxel_size_m "
         << map.config().voxel_size_m << ", occupied_reflectance " << options.occupied_reflectance
         << "\nelement vertex " << vertices.size() << "\n"
         << "property float x\nproperty float y\nproperty float z\n"
         << "property float reflectance\n"
         << "property float p_static\nproperty float p_movable\nproperty float p_moving\n"
         << "property float p_miss\n"
         << "property uchar most_likely\n"
         << "property uint last_break_scan\n"
         << "property float hits\nproperty float misses\n"
         << "end_header\n";
  constexpr size_t kVertexBytes = 4 * 3 + 4 + 4 * 4 + 1 + 4 + 4 * 2;
  std::string out = std::move(header).str();
  out.reserve(out.size() + vertices.size() * kVertexBytes);
  for (const PlyVertex& v : vertices) {
    const Eigen::Vector3f p = map.CellCenter(v.cell);
    const CellEstimate& e = v.estimate;
    PutF32(out, p.x());
    PutF32(out, p.y());
    PutF32(out, p.z());
    PutF32(out, e.reflectance);
    PutF32(out, e.types.p_static);
    PutF32(out, e.types.p_movable);
    PutF32(out, e.types.p_moving);
    PutF32(out, e.histogram[3]);
    out.push_back(static_cast<char>(static_cast<uint8_t>(e.most_likely)));
    PutU32(out, e.last_break_scan);
    PutF32(out, e.hits);
    PutF32(out, e.misses);
  }
  return out;
}

Status ErrnoStatus(int err, const std::string& what) {
  const std::string m = what + ": " + std::strerror(err);
  switch (err) {
    case ENOENT:
    case ENOTDIR: return NotFoundError(m);
    case EACCES:
    case EPERM:
    case EROFS: return PermissionDeniedError(m);
    case ENOSPC: return ResourceExhaustedError(m);
    default: return UnavailableError(m);
  }
}

}  // namespace

StatusOr<std::string> ExportMapToBytes(const MultiClassMap& map, ExportFormat format,
                                       const ExportOptions& options) {
  MAPSERVER_RETURN_IF_ERROR(ValidateOptions(options));
  switch (format) {
    case ExportFormat::kOctomapBt: return WriteBt(map, options);
    case ExportFormat::kOctomapOt: return WriteOt(map, options);
    case ExportFormat::kPly: return WritePly(map, options);
  }
  return InvalidArgumentError("export: unknown format " +
                              std::to_string(static_cast<int>(format)));
}

Status ExportMapToFile(const MultiClassMap& map, ExportFormat format, const std::string& path,
                       const ExportOptions& options) {
  auto bytes = ExportMapToBytes(map, format, options);
  if (!bytes.ok()) {
    return {bytes.status().code(), "'" + path + "': " + bytes.status().message()};
  }
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return ErrnoStatus(errno, "export: cannot open '" + path + "' for writing");
  errno = 0;
  const bool wrote = std::fwrite(bytes->data(), 1, bytes->size(), f) == bytes->size();
  int err = wrote ? 0 : errno;
  const bool closed = std::fclose(f) == 0;
  if (!closed && err == 0) err = errno;
  if (!wrote || !closed) {
    std::remove(path.c_str());  // a partial file must not pass for an export
    return ErrnoStatus(err != 0 ? err : EIO, "export: cannot write '" + path + "'");
  }
  return Status::Ok();
}

std::optional<ExportFormat> ExportFormatFromName(std::string_view name) {
  if (!name.empty() && name.front() == '.') name.remove_prefix(1);
  std::string lower(name);
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  if (lower == "bt") return ExportFormat::kOctomapBt;
  if (lower == "ot") return ExportFormat::kOctomapOt;
  if (lower == "ply") return ExportFormat::kPly;
  return std::nullopt;
}

std::string_view ExportFormatName(ExportFormat format) {
  switch (format) {
    case ExportFormat::kOctomapBt: return "bt";
    case ExportFormat::kOctomapOt: return "ot";
    case ExportFormat::kPly: return "ply";
  }
  return "unknown";
}

}  // namespace mapserver::mapping

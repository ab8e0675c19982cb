#include "server/core/mapping/export.h"

#include <gtest/gtest.h>

#include "tests/core/mapping/map_test_util.h"
#include <octomap/ColorOcTree.h>
#include <octomap/OcTree.h>

#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>
#include <type_traits>
#include <vector>

#include "tests/testdata/testdata.h"

namespace mapserver::mapping {
namespace {

using testing::MakeMap;
using testing::SmallConfig;

using Key3 = std::tuple<int32_t, int32_t, int32_t>;
constexpr int kMaxDepth = 16;
constexpr int32_t kKeyOffset = 1 << 15;

Key3 K(const CellIndex& c) { return {c.x, c.y, c.z}; }

void Integrate(MultiClassMap& map, const std::vector<PointXYZI>& points_sensor,
               const std::vector<DynamicProbabilities>& probs,
               const Eigen::Vector3d& sensor_map = Eigen::Vector3d::Zero()) {
  ScanInput in;
  in.points_sensor = points_sensor;
  in.probabilities = probs;
  in.T_map_sensor = Transform3d::Identity();
  in.T_map_sensor.translation() = sensor_map;
  map.Integrate(in);
}

// A 2x2x2 cube of cells starting at the even cell `min` (one OctoMap node at depth 15), each cell
// hit once from a sensor outside its own corner, so no ray crosses another cell of the cube.
// types[dx + 2 dy + 4 dz] is the type of the hit in cell min + (dx, dy, dz).
void IntegrateCube(MultiClassMap& map, const CellIndex& min, const std::array<DynamicType, 8>& types) {
  const double s = map.config().voxel_size_m;
  for (int i = 0; i < 8; ++i) {
    const int d[3] = {i & 1, (i >> 1) & 1, (i >> 2) & 1};
    const int32_t c[3] = {min.x + d[0], min.y + d[1], min.z + d[2]};
    const Eigen::Vector3d outward(d[0] ? 0.8 : -0.8, d[1] ? 0.7 : -0.7, d[2] ? 0.6 : -0.6);
    // The target lies in the outer half of its cell: the ray from the sensor only ever has
    // coordinates beyond it, i.e. never inside the other seven cells.
    Eigen::Vector3d target;
    for (int a = 0; a < 3; ++a) target[a] = (c[a] + (d[a] ? 0.8 : 0.2)) * s;
    const Eigen::Vector3d sensor = target + outward;
    const Eigen::Vector3f p = (target - sensor).cast<float>();
    Integrate(map, {{p.x(), p.y(), p.z(), 0.f}}, {DynamicProbabilities::Certain(types[i])}, sensor);
  }
}

constexpr CellIndex kMixedCube{-30, -30, 0};
constexpr CellIndex kStaticCube{-30, 30, 0};

// A wall of static hits, the face of a movable box and a moving column, three scans from the
// origin; then a cube of mixed types and a cube of static cells (see IntegrateCube).
std::unique_ptr<MultiClassMap> SceneMap() {
  auto map = MakeMap(SmallConfig());
  if (!map) return nullptr;
  std::vector<PointXYZI> pts;
  std::vector<DynamicProbabilities> probs;
  auto add = [&](int x, int y, int z, DynamicType t) {
    const Eigen::Vector3f c = map->CellCenter({x, y, z});
    pts.push_back({c.x(), c.y(), c.z(), 0.f});
    probs.push_back(DynamicProbabilities::Certain(t));
  };
  for (int y = -10; y <= 10; ++y)
    for (int z = 0; z < 10; ++z) add(30, y, z, DynamicType::kStatic);
  for (int x = -3; x <= 3; ++x)
    for (int z = 0; z < 6; ++z) add(x, 20, z, DynamicType::kMovable);
  for (int z = 0; z < 10; ++z) add(-21, 0, z, DynamicType::kMoving);
  for (int scan = 0; scan < 3; ++scan) Integrate(*map, pts, probs);
  using T = DynamicType;
  IntegrateCube(*map, kMixedCube,
                {T::kMovable, T::kStatic, T::kStatic, T::kStatic, T::kStatic, T::kStatic, T::kStatic, T::kMoving});
  IntegrateCube(*map, kStaticCube,
                {T::kStatic, T::kStatic, T::kStatic, T::kStatic, T::kStatic, T::kStatic, T::kStatic, T::kStatic});
  return map;
}

struct MapCells {
  std::map<Key3, CellEstimate> occupied;
  std::set<Key3> free;
};

MapCells CellsOf(const MultiClassMap& map, float threshold = 0.5f) {
  MapCells out;
  EXPECT_TRUE(map.ForEachBlock([&](const Block& b) {
    b.ForEachCell(map.config(), [&](uint32_t local, const CellEstimate& e) {
      const Key3 k = K(CellOfLocal(b.coord(), local));
      if (e.reflectance >= threshold) {
        out.occupied.emplace(k, e);
      } else {
        out.free.insert(k);
      }
    });
  }).ok());
  return out;
}

struct TreeCells {
  std::map<Key3, octomap::ColorOcTreeNode::Color> occupied;  // colour only for ColorOcTree
  std::set<Key3> free;
  size_t leaves_off_depth = 0;   // leaves above full depth (0 after expand())
  size_t centre_mismatches = 0;  // leaf centres that differ from the map's cell centre
};

// Leaves of an expanded tree as map cells, with their centres checked against the map's.
template <typename Tree>
TreeCells LeavesOf(const Tree& tree, const MultiClassMap& map) {
  TreeCells out;
  for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
    if (static_cast<int>(it.getDepth()) != kMaxDepth) {
      ++out.leaves_off_depth;
      continue;
    }
    const octomap::OcTreeKey key = it.getKey();
    const CellIndex c{static_cast<int32_t>(key[0]) - kKeyOffset, static_cast<int32_t>(key[1]) - kKeyOffset,
                      static_cast<int32_t>(key[2]) - kKeyOffset};
    const octomap::point3d p = it.getCoordinate();
    const Eigen::Vector3f centre = map.CellCenter(c);
    if ((Eigen::Vector3f(p.x(), p.y(), p.z()) - centre).cwiseAbs().maxCoeff() > 1e-5f) ++out.centre_mismatches;
    if (tree.isNodeOccupied(*it)) {
      octomap::ColorOcTreeNode::Color color;
      if constexpr (std::is_same_v<Tree, octomap::ColorOcTree>) color = it->getColor();
      out.occupied.emplace(K(c), color);
    } else {
      out.free.insert(K(c));
    }
  }
  return out;
}

// Depth of the leaf that holds `cell`, or -1.
template <typename Tree>
int LeafDepthOf(const Tree& tree, const CellIndex& cell) {
  const octomap::OcTreeKey key(static_cast<octomap::key_type>(cell.x + kKeyOffset),
                               static_cast<octomap::key_type>(cell.y + kKeyOffset),
                               static_cast<octomap::key_type>(cell.z + kKeyOffset));
  for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
    const int shift = kMaxDepth - static_cast<int>(it.getDepth());
    const octomap::OcTreeKey k = it.getKey();
    bool inside = true;
    for (int a = 0; a < 3; ++a) inside = inside && (k[a] >> shift) == (key[a] >> shift);
    if (inside) return static_cast<int>(it.getDepth());
  }
  return -1;
}

template <typename V>
std::set<Key3> Keys(const std::map<Key3, V>& m) {
  std::set<Key3> s;
  for (const auto& [k, v] : m) s.insert(k);
  return s;
}

size_t CountType(const MapCells& cells, DynamicType t) {
  size_t n = 0;
  for (const auto& [k, e] : cells.occupied) n += e.most_likely == t ? 1 : 0;
  return n;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return {};
  std::string s(static_cast<size_t>(in.tellg()), '\0');
  in.seekg(0);
  in.read(s.data(), static_cast<std::streamsize>(s.size()));
  return in ? s : std::string();
}

std::unique_ptr<octomap::OcTree> ReadBt(const std::string& bytes, double resolution) {
  auto tree = std::make_unique<octomap::OcTree>(resolution);
  std::istringstream is(bytes);
  if (!tree->readBinary(is)) return nullptr;
  return tree;
}

octomap::ColorOcTreeNode::Color ColorOf(DynamicType t) {
  const ExportColor c = t == DynamicType::kStatic ? kStaticColor
                        : t == DynamicType::kMovable ? kMovableColor : kMovingColor;
  return {c.r, c.g, c.b};
}

TEST(ExportTest, SceneHasEveryTypeOccupiedAndFreeCells) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  const MapCells cells = CellsOf(*map);
  EXPECT_GE(CountType(cells, DynamicType::kStatic), 21u * 10u);
  EXPECT_GE(CountType(cells, DynamicType::kMovable), 7u * 6u);
  EXPECT_GE(CountType(cells, DynamicType::kMoving), 10u);
  EXPECT_GT(cells.free.size(), 1000u);
  ASSERT_TRUE(cells.occupied.count({-29, -29, 1}));
  EXPECT_EQ(cells.occupied.at({-29, -29, 1}).most_likely, DynamicType::kMoving);
  EXPECT_EQ(cells.occupied.at({-30, -30, 0}).most_likely, DynamicType::kMovable);
}

TEST(ExportTest, BtBytesHoldTheOccupiedAndFreeCells) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  const MapCells cells = CellsOf(*map);
  auto bytes = ExportMapToBytes(*map, ExportFormat::kOctomapBt);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  auto tree = ReadBt(*bytes, 0.5);  // the file's resolution replaces this one
  ASSERT_TRUE(tree);
  EXPECT_DOUBLE_EQ(tree->getResolution(), 0.1);
  // Pruned: the all-static cube is one leaf at depth 15; in .bt the mixed cube is too.
  EXPECT_EQ(LeafDepthOf(*tree, kStaticCube), kMaxDepth - 1);
  EXPECT_EQ(LeafDepthOf(*tree, kMixedCube), kMaxDepth - 1);
  const size_t pruned_leaves = tree->getNumLeafNodes();
  tree->expand();
  EXPECT_GT(tree->getNumLeafNodes(), pruned_leaves);
  const TreeCells leaves = LeavesOf(*tree, *map);
  EXPECT_EQ(leaves.leaves_off_depth, 0u);
  EXPECT_EQ(leaves.centre_mismatches, 0u);
  EXPECT_EQ(Keys(leaves.occupied), Keys(cells.occupied));
  EXPECT_EQ(leaves.free, cells.free);
}

TEST(ExportTest, BtFileLoadsWithOctomap) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  const MapCells cells = CellsOf(*map);
  testdata::TempDir dir;
  const std::string path = dir.File("map.bt");
  const Status st = ExportMapToFile(*map, ExportFormat::kOctomapBt, path);
  ASSERT_TRUE(st.ok()) << st.ToString();
  octomap::OcTree tree(0.1);
  ASSERT_TRUE(tree.readBinary(path));
  tree.expand();
  const TreeCells leaves = LeavesOf(tree, *map);
  EXPECT_EQ(Keys(leaves.occupied), Keys(cells.occupied));
  EXPECT_EQ(leaves.free, cells.free);
  // The file is exactly the bytes export.
  auto bytes = ExportMapToBytes(*map, ExportFormat::kOctomapBt);
  ASSERT_TRUE(bytes.ok());
  EXPECT_EQ(ReadFile(path), *bytes);
}

TEST(ExportTest, WithoutFreeOnlyOccupiedCellsAreKnown) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  const MapCells cells = CellsOf(*map);
  ExportOptions opt;
  opt.include_free = false;
  auto bytes = ExportMapToBytes(*map, ExportFormat::kOctomapBt, opt);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  auto tree = ReadBt(*bytes, 0.1);
  ASSERT_TRUE(tree);
  tree->expand();
  const TreeCells leaves = LeavesOf(*tree, *map);
  EXPECT_TRUE(leaves.free.empty());
  EXPECT_EQ(Keys(leaves.occupied), Keys(cells.occupied));
}

TEST(ExportTest, ThresholdSelectsTheOccupiedCells) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  ExportOptions opt;
  opt.occupied_reflectance = 0.99f;  // above the wall's cells (0.98 after three static hits)
  const MapCells cells = CellsOf(*map, opt.occupied_reflectance);
  const MapCells default_cells = CellsOf(*map);
  ASSERT_LT(cells.occupied.size(), default_cells.occupied.size());  // the threshold matters here
  ASSERT_GT(cells.free.size(), default_cells.free.size());
  auto bytes = ExportMapToBytes(*map, ExportFormat::kOctomapBt, opt);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  auto tree = ReadBt(*bytes, 0.1);
  ASSERT_TRUE(tree);
  tree->expand();
  const TreeCells leaves = LeavesOf(*tree, *map);
  EXPECT_EQ(Keys(leaves.occupied), Keys(cells.occupied));
  EXPECT_EQ(leaves.free, cells.free);
}

TEST(ExportTest, OtIsAColorOcTreeColouredByType) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  const MapCells cells = CellsOf(*map);
  testdata::TempDir dir;
  const std::string path = dir.File("map.ot");
  const Status st = ExportMapToFile(*map, ExportFormat::kOctomapOt, path);
  ASSERT_TRUE(st.ok()) << st.ToString();
  std::unique_ptr<octomap::AbstractOcTree> abstract(octomap::AbstractOcTree::read(path));
  ASSERT_TRUE(abstract);
  EXPECT_EQ(abstract->getTreeType(), "ColorOcTree");
  auto* tree = dynamic_cast<octomap::ColorOcTree*>(abstract.get());
  ASSERT_NE(tree, nullptr);
  EXPECT_DOUBLE_EQ(tree->getResolution(), 0.1);
  // Same-coloured cells are merged, differently coloured ones are not.
  EXPECT_EQ(LeafDepthOf(*tree, kStaticCube), kMaxDepth - 1);
  EXPECT_EQ(LeafDepthOf(*tree, kMixedCube), kMaxDepth);
  tree->expand();
  const TreeCells leaves = LeavesOf(*tree, *map);
  EXPECT_EQ(leaves.leaves_off_depth, 0u);
  EXPECT_EQ(leaves.centre_mismatches, 0u);
  EXPECT_EQ(Keys(leaves.occupied), Keys(cells.occupied));
  EXPECT_EQ(leaves.free, cells.free);
  size_t wrong = 0;
  for (const auto& [k, e] : cells.occupied) {
    auto it = leaves.occupied.find(k);
    if (it != leaves.occupied.end() && !(it->second == ColorOf(e.most_likely))) ++wrong;
  }
  EXPECT_EQ(wrong, 0u);
  EXPECT_EQ(leaves.occupied.at({-29, -29, 1}), ColorOf(DynamicType::kMoving));
  EXPECT_EQ(leaves.occupied.at({-30, -30, 0}), ColorOf(DynamicType::kMovable));
  EXPECT_EQ(leaves.occupied.at({-30, -29, 0}), ColorOf(DynamicType::kStatic));
}

// A PLY file read back: header lines and the vertex records.
struct Ply {
  std::vector<std::string> header;
  size_t vertices = 0;
  std::string data;
};

std::optional<Ply> ParsePly(const std::string& bytes) {
  const std::string end = "end_header\n";
  const size_t pos = bytes.find(end);
  if (pos == std::string::npos) return std::nullopt;
  Ply ply;
  std::istringstream header(bytes.substr(0, pos));
  for (std::string line; std::getline(header, line);) {
    if (line.rfind("element vertex ", 0) == 0) ply.vertices = std::stoul(line.substr(15));
    if (line.rfind("comment", 0) != 0) ply.header.push_back(line);
  }
  ply.data = bytes.substr(pos + end.size());
  return ply;
}

// Little-endian readers of one vertex record.
class Reader {
 public:
  explicit Reader(const char* p) : p_(p) {}
  uint32_t U32() {
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(static_cast<uint8_t>(p_[i])) << (8 * i);
    p_ += 4;
    return v;
  }
  float F32() { return std::bit_cast<float>(U32()); }
  uint8_t U8() { return static_cast<uint8_t>(*p_++); }

 private:
  const char* p_;
};

TEST(ExportTest, PlyHoldsOneVertexPerOccupiedCellWithItsEstimate) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  const MapCells cells = CellsOf(*map);
  auto bytes = ExportMapToBytes(*map, ExportFormat::kPly);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  auto ply = ParsePly(*bytes);
  ASSERT_TRUE(ply);
  const std::vector<std::string> want_header{
      "ply", "format binary_little_endian 1.0", "element vertex " + std::to_string(cells.occupied.size()),
      "property float x", "property float y", "property float z", "property float reflectance",
      "property float p_static", "property float p_movable", "property float p_moving",
      "property float p_miss", "property uchar most_likely", "property uint last_break_scan",
      "property float hits", "property float misses"};
  EXPECT_EQ(ply->header, want_header);
  constexpr size_t kVertexBytes = 45;
  ASSERT_EQ(ply->vertices, cells.occupied.size());
  ASSERT_EQ(ply->data.size(), ply->vertices * kVertexBytes);

  std::set<Key3> seen;
  size_t mismatches = 0;
  for (size_t i = 0; i < ply->vertices; ++i) {
    Reader r(ply->data.data() + i * kVertexBytes);
    const float x = r.F32(), y = r.F32(), z = r.F32();
    const CellIndex c = map->CellOfPoint(Eigen::Vector3d(x, y, z));
    seen.insert(K(c));
    auto it = cells.occupied.find(K(c));
    if (it == cells.occupied.end()) {
      ++mismatches;
      continue;
    }
    const CellEstimate& e = it->second;
    const float refl = r.F32(), ps = r.F32(), pmv = r.F32(), pmg = r.F32(), pmiss = r.F32();
    const uint8_t ml = r.U8();
    const uint32_t brk = r.U32();
    const float hits = r.F32(), misses = r.F32();
    const bool same = Eigen::Vector3f(x, y, z) == map->CellCenter(c) && refl == e.reflectance &&
                      ps == e.types.p_static && pmv == e.types.p_movable && pmg == e.types.p_moving &&
                      pmiss == e.histogram[3] && ml == static_cast<uint8_t>(e.most_likely) &&
                      brk == e.last_break_scan && hits == e.hits && misses == e.misses;
    if (!same) ++mismatches;
  }
  EXPECT_EQ(mismatches, 0u);
  EXPECT_EQ(seen, Keys(cells.occupied));

  // A few values by hand: the moving corner of the mixed cube, hit once in scan 3 + 8.
  const auto& moving = cells.occupied.at({-29, -29, 1});
  EXPECT_EQ(moving.most_likely, DynamicType::kMoving);
  EXPECT_EQ(moving.hits, 1.f);
  EXPECT_EQ(moving.last_break_scan, 11u);
  bool found = false;
  for (size_t i = 0; i < ply->vertices; ++i) {
    Reader r(ply->data.data() + i * kVertexBytes);
    const float x = r.F32(), y = r.F32(), z = r.F32();
    if (K(map->CellOfPoint(Eigen::Vector3d(x, y, z))) != Key3{-29, -29, 1}) continue;
    found = true;
    EXPECT_NEAR(x, -2.85f, 1e-6f);
    EXPECT_NEAR(y, -2.85f, 1e-6f);
    EXPECT_NEAR(z, 0.15f, 1e-6f);
    r.F32();
    r.F32();
    r.F32();
    EXPECT_NEAR(r.F32(), 1.f, 1e-6f);  // p_moving
    r.F32();
    EXPECT_EQ(r.U8(), 2u);
    EXPECT_EQ(r.U32(), 11u);
    EXPECT_EQ(r.F32(), 1.f);
    EXPECT_EQ(r.F32(), 0.f);
  }
  EXPECT_TRUE(found);
}

TEST(ExportTest, PlyThresholdZeroWritesEveryKnownCell) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  ExportOptions opt;
  opt.occupied_reflectance = 0.f;
  auto bytes = ExportMapToBytes(*map, ExportFormat::kPly, opt);
  ASSERT_TRUE(bytes.ok());
  auto ply = ParsePly(*bytes);
  ASSERT_TRUE(ply);
  EXPECT_EQ(ply->vertices, map->Stats().known_cells);
}

TEST(ExportTest, ExportsAreDeterministic) {
  auto a = SceneMap();
  auto b = SceneMap();
  ASSERT_TRUE(a && b);
  for (ExportFormat f : {ExportFormat::kOctomapBt, ExportFormat::kOctomapOt, ExportFormat::kPly}) {
    auto x = ExportMapToBytes(*a, f);
    auto y = ExportMapToBytes(*b, f);
    ASSERT_TRUE(x.ok() && y.ok());
    EXPECT_EQ(*x, *y) << ExportFormatName(f);
  }
}

TEST(ExportTest, EmptyMapExports) {
  auto map = MakeMap(SmallConfig());
  ASSERT_TRUE(map);
  auto bt = ExportMapToBytes(*map, ExportFormat::kOctomapBt);
  ASSERT_TRUE(bt.ok()) << bt.status().ToString();
  auto tree = ReadBt(*bt, 0.1);
  ASSERT_TRUE(tree);
  EXPECT_EQ(tree->size(), 0u);
  auto ply = ExportMapToBytes(*map, ExportFormat::kPly);
  ASSERT_TRUE(ply.ok());
  auto parsed = ParsePly(*ply);
  ASSERT_TRUE(parsed);
  EXPECT_EQ(parsed->vertices, 0u);
  EXPECT_TRUE(parsed->data.empty());
}

TEST(ExportTest, BadPathGivesAStatusNamingIt) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  testdata::TempDir dir;
  const std::string path = dir.File("no-such-dir/map.bt");
  const Status st = ExportMapToFile(*map, ExportFormat::kOctomapBt, path);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), StatusCode::kNotFound);
  EXPECT_NE(st.message().find(path), std::string::npos) << st.message();
  // A directory is not a file either.
  const Status dir_st = ExportMapToFile(*map, ExportFormat::kPly, dir.path());
  ASSERT_FALSE(dir_st.ok());
  EXPECT_NE(dir_st.message().find(dir.path()), std::string::npos) << dir_st.message();
}

TEST(ExportTest, RejectsBadOptions) {
  auto map = SceneMap();
  ASSERT_TRUE(map);
  for (float t : {-0.1f, 1.5f, std::nanf("")}) {
    ExportOptions opt;
    opt.occupied_reflectance = t;
    auto bytes = ExportMapToBytes(*map, ExportFormat::kPly, opt);
    ASSERT_FALSE(bytes.ok()) << t;
    EXPECT_EQ(bytes.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(bytes.status().message().find("occupied_reflectance"), std::string::npos);
  }
  auto bad = ExportMapToBytes(*map, static_cast<ExportFormat>(7));
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
}

TEST(ExportTest, CellsBeyondTheOctomapKeyRangeAreAnErrorForTreesOnly) {
  auto map = MakeMap(SmallConfig());
  ASSERT_TRUE(map);
  // Sensor 4 km out: cell x ~ 40010 > 2^15.
  Integrate(*map, {{1.f, 0.05f, 0.05f, 0.f}}, {}, Eigen::Vector3d(4000.0, 0.0, 0.0));
  auto bt = ExportMapToBytes(*map, ExportFormat::kOctomapBt);
  ASSERT_FALSE(bt.ok());
  EXPECT_EQ(bt.status().code(), StatusCode::kOutOfRange);
  testdata::TempDir dir;
  const std::string path = dir.File("far.ot");
  const Status st = ExportMapToFile(*map, ExportFormat::kOctomapOt, path);
  EXPECT_EQ(st.code(), StatusCode::kOutOfRange);
  EXPECT_NE(st.message().find(path), std::string::npos);
  auto ply = ExportMapToBytes(*map, ExportFormat::kPly);
  ASSERT_TRUE(ply.ok());
  EXPECT_EQ(ParsePly(*ply)->vertices, 1u);
}

TEST(ExportTest, FormatNames) {
  EXPECT_EQ(ExportFormatFromName("bt"), ExportFormat::kOctomapBt);
  EXPECT_EQ(ExportFormatFromName("ot"), ExportFormat::kOctomapOt);
  EXPECT_EQ(ExportFormatFromName("ply"), ExportFormat::kPly);
  EXPECT_EQ(ExportFormatFromName(".PLY"), ExportFormat::kPly);
  EXPECT_EQ(ExportFormatFromName("pcd"), std::nullopt);
  EXPECT_EQ(ExportFormatFromName(""), std::nullopt);
  EXPECT_EQ(ExportFormatFromName("bt2"), std::nullopt);
  for (ExportFormat f : {ExportFormat::kOctomapBt, ExportFormat::kOctomapOt, ExportFormat::kPly}) {
    EXPECT_EQ(ExportFormatFromName(ExportFormatName(f)), f);
  }
}

// Occupied leaves of a pruned tree, counted at full depth.
template <typename Tree>
size_t OccupiedCellsAtFullDepth(const Tree& tree) {
  size_t n = 0;
  for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
    if (tree.isNodeOccupied(*it)) n += size_t{1} << (3 * (kMaxDepth - static_cast<int>(it.getDepth())));
  }
  return n;
}

TEST(ExportTest, RealKittiScanExports) {
  const std::string path = testdata::DataPath("kitti00-semantic-mini/velodyne/000000.bin");
  std::ifstream in(path, std::ios::binary);
  ASSERT_TRUE(in) << "missing real data " << path;
  std::vector<PointXYZI> pts;
  for (float v[4]; in.read(reinterpret_cast<char*>(v), sizeof(v));) pts.push_back({v[0], v[1], v[2], v[3]});
  ASSERT_GT(pts.size(), 100000u);

  MapConfig config;
  config.voxel_size_m = 0.2;
  auto map = MakeMap(config);
  ASSERT_TRUE(map);
  Integrate(*map, pts, {});
  const MapCells cells = CellsOf(*map);
  ASSERT_GT(cells.occupied.size(), 10000u);

  auto bt = ExportMapToBytes(*map, ExportFormat::kOctomapBt);
  ASSERT_TRUE(bt.ok()) << bt.status().ToString();
  auto tree = ReadBt(*bt, 0.2);
  ASSERT_TRUE(tree);
  EXPECT_EQ(OccupiedCellsAtFullDepth(*tree), cells.occupied.size());
  EXPECT_DOUBLE_EQ(tree->getResolution(), 0.2);

  auto ot = ExportMapToBytes(*map, ExportFormat::kOctomapOt);
  ASSERT_TRUE(ot.ok()) << ot.status().ToString();
  std::istringstream ot_in(*ot);
  std::unique_ptr<octomap::AbstractOcTree> ot_tree(octomap::AbstractOcTree::read(ot_in));
  auto* color_tree = dynamic_cast<octomap::ColorOcTree*>(ot_tree.get());
  ASSERT_NE(color_tree, nullptr);
  EXPECT_EQ(OccupiedCellsAtFullDepth(*color_tree), cells.occupied.size());
  auto ply = ExportMapToBytes(*map, ExportFormat::kPly);
  ASSERT_TRUE(ply.ok());
  auto parsed = ParsePly(*ply);
  ASSERT_TRUE(parsed);
  EXPECT_EQ(parsed->vertices, cells.occupied.size());
  std::cout << "KITTI 000000 at 0.2 m: " << map->Stats().known_cells << " known cells, "
            << cells.occupied.size() << " occupied; .bt " << bt->size() << " B, .ot " << ot->size()
            << " B, .ply " << ply->size() << " B; .bt tree " << tree->getNumLeafNodes() << " leaves\n";
}

}  // namespace
}  // namespace mapserver::mapping

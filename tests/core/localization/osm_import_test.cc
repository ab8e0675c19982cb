// OSM import: a constructed file (exact graph), its gzip-compressed copy, the real Karlsruhe
// extract of the KITTI drive 2011_09_30_drive_0028 and the real Monaco PBF.
#include "server/core/localization/osm_import.h"
#include "server/core/localization/osm_map.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <numeric>
#include <set>

#include "tests/testdata/testdata.h"

namespace mapserver::localization {
namespace {

using planning::kFootLayer;
using planning::kVehicleLayer;
using planning::RoadGraph;

// Nodes 1..7 about 100 m apart around (49.0, 8.4). Way 10: 1-2-3 residential "Hauptstraße",
// way 11: 2-4-5 secondary oneway=-1, way 12: 3-6 footway, way 13: 6-7 building (no highway),
// way 14: 5-7 proposed (skipped); node 99 is referenced but missing.
constexpr char kSmallOsm[] = R"(<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="handmade">
  <node id="1" lat="49.0000" lon="8.4000"/>
  <node id="2" lat="49.0000" lon="8.4014"/>
  <node id="3" lat="49.0000" lon="8.4028"/>
  <node id="4" lat="49.0009" lon="8.4014"/>
  <node id="5" lat="49.0018" lon="8.4014"/>
  <node id="6" lat="48.9991" lon="8.4028"/>
  <node id="7" lat="48.9991" lon="8.4042"/>
  <way id="10"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/><tag k="name" v="Hauptstraße"/></way>
  <way id="11"><nd ref="2"/><nd ref="4"/><nd ref="99"/><nd ref="5"/><tag k="highway" v="secondary"/><tag k="oneway" v="-1"/></way>
  <way id="12"><nd ref="3"/><nd ref="6"/><tag k="highway" v="footway"/></way>
  <way id="13"><nd ref="6"/><nd ref="7"/><tag k="building" v="yes"/></way>
  <way id="14"><nd ref="5"/><nd ref="7"/><tag k="highway" v="proposed"/></way>
</osm>
)";

GeoProjection Projection(double lat, double lon) {
  StatusOr<GeoProjection> p = GeoProjection::Create({lat, lon, 0.0});
  EXPECT_TRUE(p.ok());
  return *p;
}

void ExpectSmallGraph(const RoadNetwork& net) {
  const RoadGraph& g = net.graph;
  EXPECT_EQ(net.stats.ways_read, 5u);
  EXPECT_EQ(net.stats.highway_ways, 3u);
  EXPECT_EQ(net.stats.vehicle_ways, 2u);
  EXPECT_EQ(net.stats.foot_ways, 3u);  // residential and secondary are walkable too
  EXPECT_EQ(net.stats.oneway_ways, 1u);
  EXPECT_EQ(net.stats.reversed_ways, 1u);
  EXPECT_EQ(net.stats.nodes_missing, 1u);
  // Nodes: way ends 1, 3, 5, 6 and the junction 2 (4 is an inner shape point).
  ASSERT_EQ(g.nodes_map.size(), 5u);
  ASSERT_EQ(g.node_osm_ids.size(), 5u);
  std::set<int64_t> ids(g.node_osm_ids.begin(), g.node_osm_ids.end());
  EXPECT_EQ(ids, (std::set<int64_t>{1, 2, 3, 5, 6}));
  ASSERT_EQ(g.edges.size(), 4u);  // 1-2, 2-3, 5-2 (reversed), 3-6
  std::map<std::pair<int64_t, int64_t>, const planning::RoadEdge*> by_ends;
  for (const auto& e : g.edges) by_ends[{g.node_osm_ids[e.from], g.node_osm_ids[e.to]}] = &e;
  ASSERT_TRUE(by_ends.count({1, 2}));
  ASSERT_TRUE(by_ends.count({2, 3}));
  ASSERT_TRUE(by_ends.count({5, 2})) << "oneway=-1 is stored reversed";
  ASSERT_TRUE(by_ends.count({3, 6}));
  const auto& main = *by_ends[{1, 2}];
  EXPECT_EQ(main.highway, "residential");
  EXPECT_EQ(main.name, "Hauptstraße");
  EXPECT_EQ(main.osm_way_id, 10);
  EXPECT_FALSE(main.oneway_vehicle);
  EXPECT_EQ(main.layers, kVehicleLayer | kFootLayer);
  // 0.0014° of longitude at 49° N is ~102.2 m.
  EXPECT_NEAR(main.length_m, 102.2, 0.5);
  EXPECT_NEAR(main.shape_map.front().x(), 0.0, 1e-6);
  EXPECT_NEAR(main.shape_map.back().x(), 102.2, 0.5);
  const auto& sec = *by_ends[{5, 2}];
  EXPECT_TRUE(sec.oneway_vehicle);
  ASSERT_EQ(sec.shape_map.size(), 3u);  // 5, 4, 2 (99 missing)
  EXPECT_GT(sec.shape_map.front().y(), sec.shape_map.back().y());  // from north to south
  EXPECT_NEAR(sec.length_m, 200.2, 1.0);
  const auto& foot = *by_ends[{3, 6}];
  EXPECT_EQ(foot.layers, kFootLayer);
  EXPECT_FALSE(foot.oneway_vehicle);
  EXPECT_EQ(g.nodes_map[main.from], main.shape_map.front());
  EXPECT_EQ(g.nodes_map[sec.to], sec.shape_map.back());
}

TEST(OsmImportTest, BuildsTheGraphOfAConstructedFileAndItsGzipCopy) {
  testdata::TempDir dir;
  ASSERT_TRUE(testdata::WriteFile(dir.File("small.osm"), kSmallOsm).ok());
  const GeoProjection proj = Projection(49.0, 8.4);
  StatusOr<RoadNetwork> net = LoadOsmRoadNetwork(dir.File("small.osm"), proj);
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  ExpectSmallGraph(*net);

  gzFile gz = gzopen(dir.File("small.osm.gz").c_str(), "wb");
  ASSERT_NE(gz, nullptr);
  ASSERT_EQ(gzwrite(gz, kSmallOsm, sizeof(kSmallOsm) - 1), static_cast<int>(sizeof(kSmallOsm) - 1));
  gzclose(gz);
  StatusOr<RoadNetwork> zipped = LoadOsmRoadNetwork(dir.File("small.osm.gz"), proj);
  ASSERT_TRUE(zipped.ok()) << zipped.status().ToString();
  ExpectSmallGraph(*zipped);

  OsmImportOptions vehicle_only;
  vehicle_only.layers = kVehicleLayer;
  StatusOr<RoadNetwork> veh = LoadOsmRoadNetwork(dir.File("small.osm"), proj, vehicle_only);
  ASSERT_TRUE(veh.ok());
  EXPECT_EQ(veh->graph.edges.size(), 3u);
  for (const auto& e : veh->graph.edges) EXPECT_EQ(e.layers & kFootLayer, 0);
}

TEST(OsmImportTest, LoadOsmMapBuildsTheProjectionGraphAndBothFields) {
  testdata::TempDir dir;
  ASSERT_TRUE(testdata::WriteFile(dir.File("small.osm"), kSmallOsm).ok());
  OsmMapOptions o;
  o.margin_m = 20.0;
  StatusOr<OsmMap> map = LoadOsmMap(dir.File("small.osm"), {49.0, 8.4, 0.0}, o);
  ASSERT_TRUE(map.ok()) << map.status().ToString();
  ExpectSmallGraph(map->network);
  ASSERT_NE(map->vehicle_field, nullptr);
  ASSERT_NE(map->vehicle_foot_field, nullptr);
  // The middle of the footway 3-6 (~50 m south of node 3): on the foot layer, 50 m from vehicle roads.
  const Eigen::Vector2d mid = map->projection.ToMap2d(48.99955, 8.4028);
  EXPECT_NEAR(map->vehicle_foot_field->BilinearM(mid), 0.0, 0.5);
  EXPECT_NEAR(map->vehicle_field->BilinearM(mid), 50.0, 1.0);
  EXPECT_EQ(map->vehicle_field->layers(), kVehicleLayer);
  EXPECT_EQ(LoadOsmMap(dir.File("small.osm"), {95.0, 8.4, 0.0}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(LoadOsmMap(dir.File("none.osm"), {49.0, 8.4, 0.0}).status().code(), StatusCode::kNotFound);
}

TEST(OsmImportTest, ReportsMissingAndBrokenFiles) {
  const GeoProjection proj = Projection(49.0, 8.4);
  EXPECT_EQ(LoadOsmRoadNetwork("/nonexistent/x.osm", proj).status().code(), StatusCode::kNotFound);
  testdata::TempDir dir;
  ASSERT_TRUE(testdata::WriteFile(dir.File("broken.osm"), "<osm version=\"0.6\"><node id=\"1\" lat=").ok());
  EXPECT_EQ(LoadOsmRoadNetwork(dir.File("broken.osm"), proj).status().code(), StatusCode::kDataLoss);
  ASSERT_TRUE(testdata::WriteFile(dir.File("bad.osm.pbf"), "not a pbf file at all").ok());
  EXPECT_EQ(LoadOsmRoadNetwork(dir.File("bad.osm.pbf"), proj).status().code(), StatusCode::kDataLoss);
}

// Found by tests/fuzz/osm_import_fuzzer (docs/fuzzing.md), in libosmium 2.19 rather than in our
// code: a PBF whose first BlobHeader has a datasize but no type makes libosmium call
// strncmp(expected, NULL, 0), formally undefined (UBSan's nonnull-attribute) though nothing is
// read. We cannot change libosmium, so the fuzz tree ignore-lists that one check in that one
// header (tests/fuzz/sanitizer_ignorelist.txt); what the import must still do is refuse the
// file with DATA_LOSS naming it. The bytes: the big-endian length 2 of the BlobHeader
// {datasize = 5}, then 5 bytes that are no Blob.
TEST(OsmImportTest, FuzzPbfBlobHeaderWithoutATypeIsDataLoss) {
  const GeoProjection proj = Projection(49.0, 8.4);
  testdata::TempDir dir;
  const std::string path = dir.File("untyped.osm.pbf");
  ASSERT_TRUE(testdata::WriteFile(path, std::string("\x00\x00\x00\x02\x18\x05\x01\x02\x03\x04\x05", 11)).ok());
  const Status status = LoadOsmRoadNetwork(path, proj).status();
  EXPECT_EQ(status.code(), StatusCode::kDataLoss) << status.ToString();
  EXPECT_EQ(status.message().rfind(path + ": cannot read OSM data", 0), 0u) << status.message();
}

size_t OpenFileDescriptors() {
  size_t n = 0;
  for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator("/proc/self/fd")) ++n;
  return n;
}

// Found by tests/fuzz/osm_import_fuzzer (docs/fuzzing.md): libosmium 2.19 gives the descriptor
// of an uncompressed PBF to its parser thread, which closes it only after a clean parse, so each
// broken PBF leaked one (the fuzzer held 19993 of them when its scratch file could no longer be
// written). The import now hands libosmium such files from memory. The broken file here is the
// real Monaco PBF cut after 100 kB.
TEST(OsmImportTest, FuzzBrokenPbfLeaksNoFileDescriptor) {
  const GeoProjection proj = Projection(43.7384, 7.4246);
  testdata::TempDir dir;
  const std::string cut = dir.File("monaco-cut.osm.pbf");
  ASSERT_TRUE(testdata::WriteTruncatedCopy(testdata::DataPath("osm/monaco.osm.pbf"), cut, 100000).ok());
  ASSERT_EQ(LoadOsmRoadNetwork(cut, proj).status().code(), StatusCode::kDataLoss);  // warm-up: pools, caches
  const size_t before = OpenFileDescriptors();
  for (int i = 0; i < 20; ++i) {
    const Status status = LoadOsmRoadNetwork(cut, proj).status();
    ASSERT_EQ(status.code(), StatusCode::kDataLoss) << status.ToString();
    EXPECT_EQ(status.message().rfind(cut + ": cannot read OSM data", 0), 0u) << status.message();
  }
  EXPECT_EQ(OpenFileDescriptors(), before);
}

TEST(OsmImportTest, HighwayLayers) {
  EXPECT_EQ(HighwayLayers("residential", ""), kVehicleLayer | kFootLayer);
  EXPECT_EQ(HighwayLayers("secondary", "no"), kVehicleLayer);
  EXPECT_EQ(HighwayLayers("motorway", ""), kVehicleLayer);
  EXPECT_EQ(HighwayLayers("footway", ""), kFootLayer);
  EXPECT_EQ(HighwayLayers("cycleway", "no"), kFootLayer);
  EXPECT_EQ(HighwayLayers("proposed", ""), 0);
  EXPECT_EQ(HighwayLayers("bus_stop", ""), 0);
}

// Sizes of the connected components (edges as undirected) among nodes touched by `layers`.
std::vector<size_t> ComponentSizes(const RoadGraph& g, uint8_t layers) {
  std::vector<uint32_t> parent(g.nodes_map.size());
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](uint32_t a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  };
  std::vector<bool> used(g.nodes_map.size(), false);
  for (const auto& e : g.edges) {
    if ((e.layers & layers) == 0) continue;
    used[e.from] = used[e.to] = true;
    parent[find(e.from)] = find(e.to);
  }
  std::map<uint32_t, size_t> sizes;
  for (uint32_t i = 0; i < used.size(); ++i) {
    if (used[i]) ++sizes[find(i)];
  }
  std::vector<size_t> out;
  for (const auto& [root, n] : sizes) out.push_back(n);
  std::sort(out.rbegin(), out.rend());
  return out;
}

TEST(OsmImportTest, RealKarlsruheExtractOfTheKittiDrive) {
  const std::string path = testdata::DataPath("osm/OSM_2011_09_30_drive_0028_small.xml");
  // Origin: the first OXTS fix of 2011_09_30_drive_0028.
  const GeoProjection proj = Projection(48.98511761552598, 8.39399876678870);
  StatusOr<RoadNetwork> net = LoadOsmRoadNetwork(path, proj);
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  const OsmImportStats& s = net->stats;
  EXPECT_EQ(s.ways_read, 1412u);
  // Counted independently over the XML with a script (the README's highway table):
  // 35 residential + 13 tertiary + 8 service + 6 secondary + 2 unclassified + 1 tertiary_link.
  EXPECT_EQ(s.vehicle_ways, 65u);
  // 61 footways (one area=yes footway dropped) + 32 cycleways + 2 steps + 2 paths + track +
  // pedestrian, plus the 55 vehicle ways without foot=no.
  EXPECT_EQ(s.foot_ways, 154u);
  EXPECT_EQ(s.highway_ways, 164u);
  EXPECT_EQ(s.oneway_ways, 24u);  // 17 residential, 6 secondary, 1 tertiary_link; oneway=no ignored
  EXPECT_EQ(s.reversed_ways, 0u);
  EXPECT_EQ(s.nodes_missing, 0u);  // the API answer carries every node of its ways

  const RoadGraph& g = net->graph;
  ASSERT_EQ(g.nodes_map.size(), g.node_osm_ids.size());
  size_t oneway_edges = 0;
  double vehicle_km = 0.0;
  std::set<int64_t> oneway_way_ids;
  for (const auto& e : g.edges) {
    ASSERT_LT(e.from, g.nodes_map.size());
    ASSERT_LT(e.to, g.nodes_map.size());
    ASSERT_GE(e.shape_map.size(), 2u);
    EXPECT_EQ(e.shape_map.front(), g.nodes_map[e.from]);
    EXPECT_EQ(e.shape_map.back(), g.nodes_map[e.to]);
    EXPECT_NEAR(e.length_m, PolylineLengthM(e.shape_map), 1e-9);
    EXPECT_GT(e.length_m, 0.0);
    if (e.oneway_vehicle) {
      ++oneway_edges;
      oneway_way_ids.insert(e.osm_way_id);
      EXPECT_TRUE(e.layers & kVehicleLayer);
    }
    if (e.layers & kVehicleLayer) vehicle_km += e.length_m / 1000.0;
  }
  EXPECT_EQ(oneway_way_ids.size(), 24u);
  EXPECT_GE(oneway_edges, 24u);
  // Ettlinger Allee (way 228960359, oneway=yes) keeps its node order: its first edge starts at
  // its first node 1490495661.
  bool found = false;
  for (const auto& e : g.edges) {
    if (e.osm_way_id == 228960359 && g.node_osm_ids[e.from] == 1490495661) {
      found = true;
      EXPECT_TRUE(e.oneway_vehicle);
      EXPECT_EQ(e.name, "Ettlinger Allee");
    }
  }
  EXPECT_TRUE(found);
  // Ways crossing the bbox are complete: the network spans ~3 km around the 750 m × 830 m bbox.
  EXPECT_GT(vehicle_km, 10.0);
  EXPECT_LT(vehicle_km, 80.0);
  EXPECT_GT(net->bounds_map.sizes().x(), 800.0);
  EXPECT_LT(net->bounds_map.sizes().x(), 4000.0);
  // Connectivity: one component holds most of the vehicle network (only ways clipped at the
  // bbox can be cut off).
  const std::vector<size_t> veh = ComponentSizes(g, kVehicleLayer);
  ASSERT_FALSE(veh.empty());
  const size_t veh_nodes = std::accumulate(veh.begin(), veh.end(), size_t{0});
  EXPECT_GE(static_cast<double>(veh[0]), 0.8 * static_cast<double>(veh_nodes))
      << "largest " << veh[0] << " of " << veh_nodes << " in " << veh.size() << " components";
  const std::vector<size_t> all = ComponentSizes(g, kVehicleLayer | kFootLayer);
  EXPECT_GE(all[0], veh[0]);  // footways join the vehicle network, never split it
  // Junctions: some nodes join three or more edges.
  std::vector<int> degree(g.nodes_map.size(), 0);
  for (const auto& e : g.edges) {
    ++degree[e.from];
    ++degree[e.to];
  }
  EXPECT_GT(std::count_if(degree.begin(), degree.end(), [](int d) { return d >= 3; }), 50);
}

TEST(OsmImportTest, RealMonacoPbf) {
  const std::string path = testdata::DataPath("osm/monaco.osm.pbf");
  const GeoProjection proj = Projection(43.7384, 7.4246);
  StatusOr<RoadNetwork> net = LoadOsmRoadNetwork(path, proj);
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  const OsmImportStats& s = net->stats;
  EXPECT_EQ(s.ways_read, 27377u);  // the README's count (osmium fileinfo)
  // About 3,500 highway tags in the file; most are travelled ways.
  EXPECT_GT(s.highway_ways, 2500u);
  EXPECT_LT(s.highway_ways, 3600u);
  EXPECT_GT(s.vehicle_ways, 1000u);
  EXPECT_GT(s.foot_ways, s.vehicle_ways);
  EXPECT_GT(s.oneway_ways, 200u);
  const RoadGraph& g = net->graph;
  EXPECT_GT(g.edges.size(), s.highway_ways);
  // City-state scale: a few kilometres across (ways may leave the header bbox a little).
  EXPECT_GT(net->bounds_map.sizes().x(), 3000.0);
  EXPECT_LT(net->bounds_map.sizes().x(), 20000.0);
  const std::vector<size_t> veh = ComponentSizes(g, kVehicleLayer);
  const size_t veh_nodes = std::accumulate(veh.begin(), veh.end(), size_t{0});
  EXPECT_GE(static_cast<double>(veh[0]), 0.8 * static_cast<double>(veh_nodes));
}

}  // namespace
}  // namespace mapserver::localization

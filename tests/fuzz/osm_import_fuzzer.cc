// Fuzz target: one OSM file -> localization::LoadOsmRoadNetwork (libosmium's XML or PBF reader,
// the highway filter, the road graph). The first input byte picks the format, the rest is the
// file: even -> `.osm` (XML), odd -> `.osm.pbf`. The import takes a path (the format comes from
// the file name), so the bytes go through a scratch file.
//
// Properties beyond "no crash": errors are DATA_LOSS naming the path; no file descriptor stays
// open after an import; an imported graph is well formed (edge ends are nodes, shapes have >= 2
// finite points from the `from` to the `to` node, lengths are the shapes' lengths, ids match
// nodes) and its counts add up.
#include <dirent.h>

#include <cmath>

#include "server/core/localization/osm_import.h"
#include "tests/fuzz/fuzz_check.h"

namespace mapserver::fuzz {
namespace {

// The origin of the Karlsruhe extract the seeds come from; any valid origin would do.
const localization::GeoProjection& Projection() {
  static const localization::GeoProjection projection =
      *localization::GeoProjection::Create({48.9844, 8.3987, 115.0});
  return projection;
}

// Entries of /proc/self/fd: a descriptor leaked per input ran the process out of them once.
size_t OpenFileDescriptors() {
  DIR* dir = opendir("/proc/self/fd");
  if (dir == nullptr) return 0;
  size_t n = 0;
  while (readdir(dir) != nullptr) ++n;
  closedir(dir);
  return n;
}

void CheckNetwork(const localization::RoadNetwork& net) {
  const planning::RoadGraph& g = net.graph;
  Require(g.nodes_map.size() == g.node_osm_ids.size(), "an OSM id per node");
  for (const planning::RoadEdge& e : g.edges) {
    Require(e.from < g.nodes_map.size() && e.to < g.nodes_map.size(), "edge ends are nodes");
    Require(e.shape_map.size() >= 2, "a shape of at least two points");
    Require(e.shape_map.front() == g.nodes_map[e.from] && e.shape_map.back() == g.nodes_map[e.to],
            "the shape runs from `from` to `to`");
    for (const Eigen::Vector2d& p : e.shape_map) Require(p.allFinite(), "finite shape points");
    Require(std::abs(e.length_m - localization::PolylineLengthM(e.shape_map)) <= 1e-6 * (1.0 + e.length_m),
            "length of the shape");
    Require(e.layers != 0, "an edge is on a layer");
  }
  const localization::OsmImportStats& s = net.stats;
  Require(s.highway_ways <= s.ways_read, "kept ways were read");
  Require(s.vehicle_ways <= s.highway_ways && s.foot_ways <= s.highway_ways, "layer counts");
  Require(s.oneway_ways <= s.vehicle_ways && s.reversed_ways <= s.oneway_ways, "one-way counts");
  Require(g.edges.empty() == net.bounds_map.isEmpty(), "bounds of the edges");
}

}  // namespace
}  // namespace mapserver::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapserver;
  if (size == 0) return 0;
  static const fuzz::ScratchFile xml(".osm");
  static const fuzz::ScratchFile pbf(".osm.pbf");
  const fuzz::ScratchFile& file = data[0] % 2 == 0 ? xml : pbf;
  if (!file.Write(fuzz::AsBytes(data + 1, size - 1))) return 0;
  const size_t descriptors = fuzz::OpenFileDescriptors();
  StatusOr<localization::RoadNetwork> net = localization::LoadOsmRoadNetwork(file.path(), fuzz::Projection());
  fuzz::Require(fuzz::OpenFileDescriptors() == descriptors, "the import closes what it opens");
  if (!net.ok()) {
    fuzz::RequireDocumentedError(net.status(), {StatusCode::kDataLoss}, "LoadOsmRoadNetwork");
    fuzz::Require(net.status().message().starts_with(file.path()), "the error names the path");
    return 0;
  }
  fuzz::CheckNetwork(*net);
  return 0;
}

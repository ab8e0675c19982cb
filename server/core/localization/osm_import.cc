#include "server/core/localization/osm_import.h"

#include <algorithm>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <osmium/handler.hpp>
#include <osmium/handler/node_locations_for_ways.hpp>
#include <osmium/index/map/flex_mem.hpp>
#include <osmium/io/any_input.hpp>
#include <osmium/osm/way.hpp>
#include <osmium/visitor.hpp>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

namespace mapserver::localization {
namespace {

using planning::kFootLayer;
using planning::kVehicleLayer;

bool OneOf(std::string_view v, std::initializer_list<std::string_view> set) {
  for (std::string_view s : set) {
    if (v == s) return true;
  }
  return false;
}

// A kept way before the graph is built: its node ids and projected locations (valid ones only).
struct RawWay {
  int64_t osm_id = 0;
  std::string highway;
  std::string name;
  uint8_t layers = 0;
  bool oneway_vehicle = false;
  std::vector<int64_t> node_ids;
  std::vector<Eigen::Vector2d> points_map;
};

class WayCollector : public osmium::handler::Handler {
 public:
  WayCollector(const GeoProjection& projection, const OsmImportOptions& options, OsmImportStats* stats)
      : projection_(projection), options_(options), stats_(stats) {}

  void way(const osmium::Way& way) {
    ++stats_->ways_read;
    const char* highway = way.tags()["highway"];
    if (highway == nullptr) return;
    const char* foot = way.tags()["foot"];
    uint8_t layers = HighwayLayers(highway, foot != nullptr ? foot : "");
    layers &= options_.layers;
    if (layers == 0) return;
    const char* area = way.tags()["area"];
    if (area != nullptr && std::strcmp(area, "yes") == 0 && (layers & kVehicleLayer) == 0 &&
        std::string_view(highway) != "pedestrian") {
      return;  // closed areas of paths are outlines, not ways
    }
    RawWay w;
    w.osm_id = way.id();
    w.highway = highway;
    if (const char* name = way.tags()["name"]; name != nullptr) w.name = name;
    w.layers = layers;
    bool reversed = false;
    if (layers & kVehicleLayer) {
      const char* oneway = way.tags()["oneway"];
      const char* junction = way.tags()["junction"];
      const std::string_view ow = oneway != nullptr ? oneway : "";
      if (OneOf(ow, {"yes", "true", "1"})) {
        w.oneway_vehicle = true;
      } else if (OneOf(ow, {"-1", "reverse"})) {
        w.oneway_vehicle = true;
        reversed = true;
      } else if (ow.empty()) {
        // Implied one-way: roundabouts and motorways (OSM conventions).
        const std::string_view j = junction != nullptr ? junction : "";
        w.oneway_vehicle = j == "roundabout" || j == "circular" || w.highway == "motorway";
      }
    }
    for (const osmium::NodeRef& n : way.nodes()) {
      if (!n.location().valid()) {
        ++stats_->nodes_missing;
        continue;
      }
      if (!w.node_ids.empty() && w.node_ids.back() == n.ref()) continue;  // repeated node
      w.node_ids.push_back(n.ref());
      w.points_map.push_back(projection_.ToMap2d(n.location().lat(), n.location().lon()));
    }
    if (w.node_ids.size() < 2) return;
    if (reversed) {
      std::reverse(w.node_ids.begin(), w.node_ids.end());
      std::reverse(w.points_map.begin(), w.points_map.end());
      ++stats_->reversed_ways;
    }
    ++stats_->highway_ways;
    if (layers & kVehicleLayer) ++stats_->vehicle_ways;
    if (layers & kFootLayer) ++stats_->foot_ways;
    if (w.oneway_vehicle) ++stats_->oneway_ways;
    ways_.push_back(std::move(w));
  }

  std::vector<RawWay>& ways() { return ways_; }

 private:
  const GeoProjection& projection_;
  const OsmImportOptions& options_;
  OsmImportStats* stats_;
  std::vector<RawWay> ways_;
};

// Splits the ways at junctions (nodes used more than once over all ways) into graph edges.
planning::RoadGraph BuildGraph(const std::vector<RawWay>& ways) {
  std::unordered_map<int64_t, uint32_t> uses;
  for (const RawWay& w : ways) {
    for (int64_t id : w.node_ids) ++uses[id];
  }
  planning::RoadGraph g;
  std::unordered_map<int64_t, uint32_t> index;
  auto node_index = [&](int64_t id, const Eigen::Vector2d& p) {
    auto [it, inserted] = index.try_emplace(id, static_cast<uint32_t>(g.nodes_map.size()));
    if (inserted) {
      g.nodes_map.push_back(p);
      g.node_osm_ids.push_back(id);
    }
    return it->second;
  };
  for (const RawWay& w : ways) {
    size_t start = 0;
    for (size_t i = 1; i < w.node_ids.size(); ++i) {
      const bool last = i + 1 == w.node_ids.size();
      if (!last && uses[w.node_ids[i]] < 2) continue;
      planning::RoadEdge e;
      e.from = node_index(w.node_ids[start], w.points_map[start]);
      e.to = node_index(w.node_ids[i], w.points_map[i]);
      e.shape_map.assign(w.points_map.begin() + static_cast<std::ptrdiff_t>(start),
                         w.points_map.begin() + static_cast<std::ptrdiff_t>(i) + 1);
      e.length_m = PolylineLengthM(e.shape_map);
      e.oneway_vehicle = w.oneway_vehicle;
      e.layers = w.layers;
      e.osm_way_id = w.osm_id;
      e.highway = w.highway;
      e.name = w.name;
      g.edges.push_back(std::move(e));
      start = i;
    }
  }
  return g;
}

}  // namespace

uint8_t HighwayLayers(std::string_view highway, std::string_view foot_tag) {
  const bool foot_no = foot_tag == "no";
  const bool foot_yes = OneOf(foot_tag, {"yes", "designated", "permissive"});
  if (OneOf(highway, {"motorway", "motorway_link", "trunk", "trunk_link"})) {
    return kVehicleLayer | (foot_yes ? kFootLayer : 0);
  }
  if (OneOf(highway, {"primary", "primary_link", "secondary", "secondary_link", "tertiary", "tertiary_link",
                      "unclassified", "residential", "service", "living_street", "road"})) {
    return kVehicleLayer | (foot_no ? 0 : kFootLayer);
  }
  if (OneOf(highway, {"footway", "cycleway", "path", "pedestrian", "steps", "bridleway", "track",
                      "corridor"})) {
    return foot_no && highway != "cycleway" ? 0 : kFootLayer;
  }
  return 0;
}

double PolylineLengthM(const std::vector<Eigen::Vector2d>& points) {
  double len = 0.0;
  for (size_t i = 1; i < points.size(); ++i) len += (points[i] - points[i - 1]).norm();
  return len;
}

StatusOr<RoadNetwork> LoadOsmRoadNetwork(const std::string& path, const GeoProjection& projection,
                                         const OsmImportOptions& options) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return NotFoundError(path + ": no such OSM file");
  RoadNetwork net;
  WayCollector collector(projection, options, &net.stats);
  // Holds an uncompressed PBF while libosmium reads it (see below).
  std::string pbf_bytes;
  try {
    osmium::io::File file(path);
    if (file.format() == osmium::io::file_format::unknown) {
      return InvalidArgumentError(path + ": unknown OSM file format (expected .osm, .osm.pbf, .osm.bz2, …)");
    }
    // libosmium 2.19 hands the descriptor of an uncompressed PBF to its parser thread, which
    // closes it only after a clean parse: every broken PBF leaked one descriptor (found by
    // tests/fuzz/osm_import_fuzzer, which ran out of them). From memory there is none to leak.
    if (file.format() == osmium::io::file_format::pbf &&
        file.compression() == osmium::io::file_compression::none) {
      std::ifstream in(path, std::ios::binary);
      pbf_bytes.resize(static_cast<size_t>(std::filesystem::file_size(path, ec)));
      if (ec || !in.read(pbf_bytes.data(), static_cast<std::streamsize>(pbf_bytes.size()))) {
        return DataLossError(path + ": cannot read OSM data: read error");
      }
      file = osmium::io::File(pbf_bytes.data(), pbf_bytes.size(), "pbf");
    }
    using Index = osmium::index::map::FlexMem<osmium::unsigned_object_id_type, osmium::Location>;
    Index index;
    osmium::handler::NodeLocationsForWays<Index> locations(index);
    locations.ignore_errors();
    osmium::io::Reader reader(file, osmium::osm_entity_bits::node | osmium::osm_entity_bits::way);
    osmium::apply(reader, locations, collector);
    reader.close();
  } catch (const std::exception& e) {
    return DataLossError(path + ": cannot read OSM data: " + e.what());
  }
  net.graph = BuildGraph(collector.ways());
  for (const planning::RoadEdge& e : net.graph.edges) {
    for (const Eigen::Vector2d& p : e.shape_map) net.bounds_map.extend(p);
  }
  return net;
}

}  // namespace mapserver::localization

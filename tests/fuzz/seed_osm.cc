#include "tests/fuzz/seed_osm.h"

#include <algorithm>
#include <exception>
#include <osmium/io/any_input.hpp>
#include <osmium/io/any_output.hpp>
#include <osmium/osm/box.hpp>
#include <osmium/osm/node.hpp>
#include <osmium/osm/way.hpp>
#include <unordered_map>
#include <vector>

namespace mapserver::fuzz {
namespace {

namespace fs = std::filesystem;

struct Tile {
  osmium::Box box;
  std::vector<const osmium::Node*> nodes;
  std::vector<const osmium::Way*> ways;
};

// Which tile of `grid` x `grid` over `extent` a location falls in.
size_t TileIndex(const osmium::Box& extent, const osmium::Location& l, int grid) {
  const auto cell = [grid](double v, double lo, double hi) {
    const int i = static_cast<int>((v - lo) / (hi - lo) * grid);
    return static_cast<size_t>(std::clamp(i, 0, grid - 1));
  };
  return cell(l.lat(), extent.bottom_left().lat(), extent.top_right().lat()) * static_cast<size_t>(grid) +
         cell(l.lon(), extent.bottom_left().lon(), extent.top_right().lon());
}

void WriteTile(const Tile& tile, const osmium::io::Header& header, const fs::path& path) {
  osmium::io::Writer writer(path.string(), header, osmium::io::overwrite::allow);
  for (const osmium::Node* n : tile.nodes) writer(*n);
  for (const osmium::Way* w : tile.ways) writer(*w);
  writer.close();
}

}  // namespace

Status OsmTileSeeds(const fs::path& out, int grid, uint64_t max_bytes, const std::string& file) {
  if (grid < 1 || grid > 64) return InvalidArgumentError("grid must be 1..64");
  try {
    osmium::io::Reader reader(file, osmium::osm_entity_bits::node | osmium::osm_entity_bits::way);
    osmium::io::Header header = reader.header();
    osmium::memory::Buffer all{1 << 20, osmium::memory::Buffer::auto_grow::yes};
    while (osmium::memory::Buffer part = reader.read()) {
      all.add_buffer(part);
      all.commit();
    }
    reader.close();
    osmium::Box extent;
    for (const osmium::Node& n : all.select<osmium::Node>()) {
      if (n.location().valid()) extent.extend(n.location());
    }
    if (!extent.valid()) return DataLossError(file + ": no node with a location");
    std::vector<Tile> tiles(static_cast<size_t>(grid) * static_cast<size_t>(grid));
    std::unordered_map<osmium::object_id_type, size_t> tile_of_node;
    for (const osmium::Node& n : all.select<osmium::Node>()) {
      if (!n.location().valid()) continue;
      const size_t t = TileIndex(extent, n.location(), grid);
      tiles[t].nodes.push_back(&n);
      tile_of_node[n.id()] = t;
    }
    for (const osmium::Way& w : all.select<osmium::Way>()) {
      std::unordered_map<size_t, int> in_tile;
      for (const osmium::NodeRef& r : w.nodes()) {
        const auto it = tile_of_node.find(r.ref());
        if (it != tile_of_node.end()) ++in_tile[it->second];
      }
      for (const auto& [t, count] : in_tile) {
        if (count >= 2) tiles[t].ways.push_back(&w);
      }
    }
    const std::string filename = fs::path(file).filename().string();
    const std::string stem = filename.substr(0, filename.find('.'));
    header.set("generator", "mapserver fuzz_seed_tool (tile of " + filename + ")");
    for (size_t t = 0; t < tiles.size(); ++t) {
      if (tiles[t].ways.empty()) continue;
      const std::string name = stem + "-tile-" + std::to_string(t / static_cast<size_t>(grid)) + "-" +
                               std::to_string(t % static_cast<size_t>(grid));
      const fs::path xml = out / (name + ".osm");
      WriteTile(tiles[t], header, xml);
      if (fs::file_size(xml) > max_bytes) {
        fs::remove(xml);
        continue;
      }
      WriteTile(tiles[t], header, out / (name + ".osm.pbf"));
    }
  } catch (const std::exception& e) {
    return DataLossError(file + ": " + e.what());
  }
  return Status::Ok();
}

}  // namespace mapserver::fuzz

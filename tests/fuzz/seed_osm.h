// OSM seeds of the fuzz tree's seed tool: small tiles cut out of a real extract (libosmium).
// Thread-safety: a free function.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

#include "common/status.h"

namespace mapserver::fuzz {

// Cuts the node extent of `file` (.osm, .osm.pbf, ...) into grid x grid tiles and writes, for
// each tile whose XML is at most `max_bytes` long and holds at least one way, the tile's nodes
// and the ways with two or more of them (their other node references kept: they go missing as
// at the edge of any extract), as <name>-tile-R-C.osm and .osm.pbf into `out`.
// Errors: INVALID_ARGUMENT for a bad grid; DATA_LOSS when libosmium cannot read or write.
Status OsmTileSeeds(const std::filesystem::path& out, int grid, uint64_t max_bytes, const std::string& file);

}  // namespace mapserver::fuzz

// Output formats of `mapctl`: JSON documents of the client types, PLY of region cells,
// PGM / PNG images of costmaps. Kept apart from the command line so tests can check them.
// Thread-safety: free functions without shared state.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "client/map_client.h"
#include "common/status.h"

namespace mapserver::client::mapctl {

nlohmann::json ToJson(const MapInfo& info);
nlohmann::json ToJson(const RobotInfo& info);
nlohmann::json ToJson(const Pose& pose);
// {"map_version", "cell_size_m", "truncated", "count", "cells": [{"center_m": [x, y, z],
// "reflectance", "p_static", "p_movable", "p_moving", "last_break_scan"}, ...]}.
nlohmann::json ToJson(const Region& region);
// Metadata plus "occupancy" and "dominant_type" as arrays of width * height numbers, row-major
// (row j = map y index j, from the minimum y).
nlohmann::json ToJson(const Costmap& costmap);

// Binary little-endian PLY, one vertex per cell: float x, y, z (cell center, map frame [m]),
// reflectance, p_static, p_movable, p_moving, uint last_break_scan. Errors: UNAVAILABLE on I/O.
Status WriteRegionPly(const Region& region, const std::string& path);

// The costmap as 8-bit grey pixels in the ROS map_server convention: the first image row is
// the largest map y (north up); occupancy p % is 254 - round(p * 254 / 100) (free white,
// occupied black), unknown 205. width * height bytes.
std::vector<uint8_t> CostmapGreyPixels(const Costmap& costmap);

// The image as binary PGM (P5) or PNG (grey, 8 bit, stored deflate blocks); chosen by the
// extension of `path` (.pgm / .png). Errors: INVALID_ARGUMENT for another extension or an
// empty costmap, UNAVAILABLE on I/O.
Status WriteCostmapImage(const Costmap& costmap, const std::string& path);

// PNG file bytes of a grey 8-bit image (exposed for tests).
std::string EncodeGreyPng(const std::vector<uint8_t>& pixels, uint32_t width, uint32_t height);

}  // namespace mapserver::client::mapctl

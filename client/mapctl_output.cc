#include "client/mapctl_output.h"

#include <algorithm>
#include <cmath>
#include <fstream>

namespace mapserver::client::mapctl {
namespace {

constexpr uint8_t kGreyUnknown = 205;
constexpr uint8_t kGreyFree = 254;

nlohmann::json ToJson(const Geodetic& point) {
  return {{"lat_deg", point.lat_deg}, {"lon_deg", point.lon_deg}, {"alt_m", point.alt_m}};
}

nlohmann::json ToJson(const Transform3d& T) {
  const Eigen::Quaterniond q(T.linear());
  return {{"translation_m", {T.translation().x(), T.translation().y(), T.translation().z()}},
          {"rotation_wxyz", {q.w(), q.x(), q.y(), q.z()}},
          {"yaw_rad", YawRad(T)}};
}

Status WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) return UnavailableError(path + ": cannot write");
  return Status::Ok();
}

void AppendU32Be(uint32_t v, std::string* out) {
  for (int i = 3; i >= 0; --i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xffu));
}

uint32_t Crc32(const std::string& bytes, size_t begin) {
  uint32_t crc = 0xffffffffu;
  for (size_t i = begin; i < bytes.size(); ++i) {
    crc ^= static_cast<unsigned char>(bytes[i]);
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

uint32_t Adler32(const std::string& bytes) {
  uint32_t a = 1, b = 0;
  for (char c : bytes) {
    a = (a + static_cast<unsigned char>(c)) % 65521u;
    b = (b + a) % 65521u;
  }
  return (b << 16) | a;
}

// A PNG chunk: length, type, data, CRC over type and data.
void AppendPngChunk(const char* type, const std::string& data, std::string* out) {
  AppendU32Be(static_cast<uint32_t>(data.size()), out);
  const size_t crc_begin = out->size();
  out->append(type, 4);
  out->append(data);
  AppendU32Be(Crc32(*out, crc_begin), out);
}

// A zlib stream of `raw` in uncompressed (stored) deflate blocks.
std::string ZlibStored(const std::string& raw) {
  std::string out = {'\x78', '\x01'};
  constexpr size_t kMaxBlock = 65535;
  size_t pos = 0;
  do {
    const size_t n = std::min(kMaxBlock, raw.size() - pos);
    const bool final_block = pos + n == raw.size();
    out.push_back(final_block ? '\x01' : '\x00');
    const auto len = static_cast<uint16_t>(n);
    const auto nlen = static_cast<uint16_t>(~len);
    out.push_back(static_cast<char>(len & 0xffu));
    out.push_back(static_cast<char>(len >> 8));
    out.push_back(static_cast<char>(nlen & 0xffu));
    out.push_back(static_cast<char>(nlen >> 8));
    out.append(raw, pos, n);
    pos += n;
  } while (pos < raw.size());
  AppendU32Be(Adler32(raw), &out);
  return out;
}

}  // namespace

nlohmann::json ToJson(const MapInfo& info) {
  return {{"map_id", info.map_id},
          {"origin", info.origin ? ToJson(*info.origin) : nlohmann::json(nullptr)},
          {"voxel_size_m", info.voxel_size_m},
          {"max_range_m", info.max_range_m},
          {"block_size_cells", info.block_size_cells},
          {"has_road_network", info.has_road_network},
          {"map_version", info.map_version},
          {"created_timestamp_s", info.created_timestamp_s},
          {"ray_tracing", info.ray_tracing},
          {"road_layer", info.road_layer}};
}

nlohmann::json ToJson(const RobotInfo& info) {
  return {{"robot_id", info.robot_id},
          {"map_id", info.map_id},
          {"role", std::string(RobotRoleName(info.role))},
          {"last_durable_seq", info.last_durable_seq},
          {"connected", info.connected},
          {"probabilities_sources", [&] {
             nlohmann::json runs = nlohmann::json::array();
             for (const ProbabilitiesSourceRun& run : info.probabilities_sources) {
               runs.push_back({{"source", run.source},
                               {"first_seq", run.first_seq},
                               {"last_seq", run.last_seq},
                               {"frames", run.frames}});
             }
             return runs;
           }()}};
}

nlohmann::json ToJson(const Pose& pose) {
  return {{"robot_id", pose.robot_id},
          {"map_id", pose.map_id},
          {"timestamp_s", pose.timestamp_s},
          {"seq", pose.seq},
          {"source", std::string(PoseSourceName(pose.source))},
          {"converged", pose.converged},
          {"t_map_base", ToJson(pose.T_map_base)},
          {"t_map_sensor", ToJson(pose.T_map_sensor)},
          {"covariance_x_y_yaw", pose.covariance_x_y_yaw},
          {"base_geodetic", ToJson(pose.base_geodetic)}};
}

nlohmann::json ToJson(const Region& region) {
  nlohmann::json cells = nlohmann::json::array();
  for (const PackedCell& c : region.cells) {
    cells.push_back({{"center_m", {c.center_x_m, c.center_y_m, c.center_z_m}},
                     {"reflectance", c.reflectance},
                     {"p_static", c.p_static},
                     {"p_movable", c.p_movable},
                     {"p_moving", c.p_moving},
                     {"last_break_scan", c.last_break_scan}});
  }
  return {{"map_version", region.map_version},
          {"cell_size_m", region.cell_size_m},
          {"truncated", region.truncated},
          {"count", region.cells.size()},
          {"cells", std::move(cells)}};
}

nlohmann::json ToJson(const Costmap& costmap) {
  return {{"map_version", costmap.map_version},
          {"origin_map_m", {costmap.origin_x_m, costmap.origin_y_m}},
          {"resolution_m", costmap.resolution_m},
          {"width", costmap.width},
          {"height", costmap.height},
          {"unknown", kCostmapUnknown},
          {"occupancy", costmap.occupancy},
          {"dominant_type", costmap.dominant_type}};
}

Status WriteRegionPly(const Region& region, const std::string& path) {
  std::string bytes =
      "ply\nformat binary_little_endian 1.0\ncomment mapserver region, map frame [m], "
      "cell_size_m " + std::to_string(region.cell_size_m) + "\nelement vertex " +
      std::to_string(region.cells.size()) +
      "\nproperty float x\nproperty float y\nproperty float z\nproperty float reflectance\n"
      "property float p_static\nproperty float p_movable\nproperty float p_moving\n"
      "property uint last_break_scan\nend_header\n";
  // The vertex record is exactly the packed cell record.
  for (const PackedCell& cell : region.cells) AppendPackedCell(cell, &bytes);
  return WriteBytes(path, bytes);
}

std::vector<uint8_t> CostmapGreyPixels(const Costmap& costmap) {
  std::vector<uint8_t> pixels(costmap.occupancy.size(), kGreyUnknown);
  for (uint32_t j = 0; j < costmap.height; ++j) {
    const size_t image_row = costmap.height - 1 - j;  // north up
    for (uint32_t i = 0; i < costmap.width; ++i) {
      const uint8_t occupancy = costmap.occupancy[size_t{j} * costmap.width + i];
      uint8_t grey = kGreyUnknown;
      if (occupancy <= 100) {
        grey = static_cast<uint8_t>(kGreyFree - std::lround(occupancy * 254.0 / 100.0));
      }
      pixels[image_row * costmap.width + i] = grey;
    }
  }
  return pixels;
}

std::string EncodeGreyPng(const std::vector<uint8_t>& pixels, uint32_t width, uint32_t height) {
  std::string png = "\x89PNG\r\n\x1a\n";
  std::string header;
  AppendU32Be(width, &header);
  AppendU32Be(height, &header);
  header += std::string{'\x08', '\x00', '\x00', '\x00', '\x00'};  // 8 bit grey, no interlace
  AppendPngChunk("IHDR", header, &png);
  std::string raw;
  raw.reserve(size_t{height} * (width + 1));
  for (uint32_t row = 0; row < height; ++row) {
    raw.push_back('\0');  // filter: none
    raw.append(reinterpret_cast<const char*>(pixels.data()) + size_t{row} * width, width);
  }
  AppendPngChunk("IDAT", ZlibStored(raw), &png);
  AppendPngChunk("IEND", "", &png);
  return png;
}

Status WriteCostmapImage(const Costmap& costmap, const std::string& path) {
  if (costmap.width == 0 || costmap.height == 0) {
    return InvalidArgumentError("costmap: the server returned an empty grid");
  }
  const std::vector<uint8_t> pixels = CostmapGreyPixels(costmap);
  if (path.ends_with(".pgm")) {
    std::string bytes = "P5\n# mapserver costmap, resolution_m " +
                        std::to_string(costmap.resolution_m) + "\n" +
                        std::to_string(costmap.width) + " " + std::to_string(costmap.height) +
                        "\n255\n";
    bytes.append(reinterpret_cast<const char*>(pixels.data()), pixels.size());
    return WriteBytes(path, bytes);
  }
  if (path.ends_with(".png")) {
    return WriteBytes(path, EncodeGreyPng(pixels, costmap.width, costmap.height));
  }
  return InvalidArgumentError("--out: " + path + ": expected a .pgm or .png file name");
}

}  // namespace mapserver::client::mapctl

// fuzz_seed_tool: writes seed inputs for the fuzz targets from the real data sets (run_fuzz.sh
// calls it when it builds a target's corpus; nothing it writes is kept in the repository).
//
//   fuzz_seed_tool pcd OUT K FILE.pcd[.xz]...   first K points of each real PCD, the file's own
//       header with WIDTH/POINTS set to K (plain and xz), and the same points as DATA ascii and
//       binary_compressed (EncodePcd)
//   fuzz_seed_tool ply OUT K FILE.bin...        first K points of each real KITTI scan as PLY:
//       binary little endian (EncodePlyBinary), ascii and binary big endian
//   fuzz_seed_tool frames OUT K SEQ_DIR OXTS_DIR   ScanFrames of KITTI odometry seq 00 (its
//       velodyne/*.bin, poses.txt, calib.txt), first K points each, with the GNSS fix of the
//       same frame from the drive's OXTS records, each also as the client sends it by default
//       (int16-delta-zstd, common/point_codec.h)
//   fuzz_seed_tool blocks OUT MAX_BYTES SEQ_DIR    the real scans of SEQ_DIR integrated into a map
//       (per-point types from its SemanticKITTI labels where it has them), every encoded block
//       of at most MAX_BYTES bytes among the richest and the plainest
//   fuzz_seed_tool osm OUT GRID MAX_BYTES FILE.osm[.pbf]   a GRID x GRID tiling of the file's
//       extent; each tile's nodes and the ways with two of them, as .osm and .osm.pbf
//
// Errors go to stderr with exit status 1; the real files are only read.
#include <algorithm>
#include <charconv>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

#include "common/point_codec.h"
#include "mapserver/v1/ingest.pb.h"
#include "proto/convert.h"
#include "readers/kitti_odometry.h"
#include "readers/kitti_oxts.h"
#include "readers/kitti_velodyne.h"
#include "readers/pcd.h"
#include "readers/ply.h"
#include "readers/semantic_kitti.h"
#include "readers/xz.h"
#include "server/core/mapping/block_codec.h"
#include "server/core/mapping/multi_class_map.h"
#include "tests/fuzz/seed_osm.h"

namespace mapserver::fuzz {
namespace {

namespace fs = std::filesystem;

Status Write(const fs::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) return UnavailableError(path.string() + ": cannot write");
  return Status::Ok();
}

std::optional<uint64_t> ParseCount(const std::string& text) {
  uint64_t v = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (error != std::errc() || end != text.data() + text.size()) return std::nullopt;
  return v;
}

Scan FirstPoints(const Scan& scan, size_t k) {
  Scan out;
  out.points_sensor.assign(scan.points_sensor.begin(),
                           scan.points_sensor.begin() + static_cast<std::ptrdiff_t>(std::min(k, scan.size())));
  if (scan.has_ring()) out.ring.assign(scan.ring.begin(), scan.ring.begin() + static_cast<std::ptrdiff_t>(out.size()));
  return out;
}

// "a.pcd.xz" -> "a".
std::string Stem(const std::string& path) {
  std::string name = fs::path(path).filename().string();
  return name.substr(0, name.find('.'));
}

// The real header with its point counts set to `k`, then the first k records of the body.
StatusOr<std::string> CutPcd(std::string_view pcd, const std::string& name, size_t k) {
  StatusOr<readers::PcdHeader> h = readers::ParsePcdHeader(pcd, name);
  if (!h.ok()) return h.status();
  if (h->data != readers::PcdDataFormat::kBinary || h->height != 1) {
    return InvalidArgumentError(name + ": only DATA binary clouds of HEIGHT 1 are cut");
  }
  k = std::min<size_t>(k, static_cast<size_t>(h->points));
  std::string out;
  std::string_view header = pcd.substr(0, h->data_offset);
  while (!header.empty()) {
    const size_t end = std::min(header.find('\n'), header.size() - 1);
    const std::string_view line = header.substr(0, end + 1);  // with its line break
    if (line.starts_with("WIDTH ")) {
      out += "WIDTH " + std::to_string(k) + "\n";
    } else if (line.starts_with("POINTS ")) {
      out += "POINTS " + std::to_string(k) + "\n";
    } else {
      out += line;
    }
    header.remove_prefix(line.size());
  }
  out += pcd.substr(h->data_offset, k * h->point_size);
  return out;
}

Status PcdSeeds(const fs::path& out, size_t k, const std::vector<std::string>& files) {
  for (const std::string& file : files) {
    StatusOr<std::string> pcd = readers::ReadFileMaybeXz(file);
    if (!pcd.ok()) return pcd.status();
    StatusOr<std::string> cut = CutPcd(*pcd, file, k);
    if (!cut.ok()) return cut.status();
    StatusOr<Scan> scan = readers::ParsePcd(*cut, file);
    if (!scan.ok()) return scan.status();
    StatusOr<std::string> xz = readers::CompressXz(*cut, 6);
    if (!xz.ok()) return xz.status();
    const std::string stem = Stem(file) + "-first" + std::to_string(scan->size());
    MAPSERVER_RETURN_IF_ERROR(Write(out / (stem + ".pcd"), *cut));
    MAPSERVER_RETURN_IF_ERROR(Write(out / (stem + ".pcd.xz"), *xz));
    MAPSERVER_RETURN_IF_ERROR(
        Write(out / (stem + "-ascii.pcd"), readers::EncodePcd(*scan, readers::PcdDataFormat::kAscii)));
    MAPSERVER_RETURN_IF_ERROR(Write(out / (stem + "-lzf.pcd"),
                                    readers::EncodePcd(*scan, readers::PcdDataFormat::kBinaryCompressed)));
  }
  return Status::Ok();
}

// x y z intensity as ascii, with a face element (none of them) as mesh files have.
std::string AsciiPly(const Scan& scan) {
  std::string out = "ply\nformat ascii 1.0\ncomment first points of a KITTI scan\nelement vertex " +
                    std::to_string(scan.size()) +
                    "\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\n"
                    "element face 0\nproperty list uchar int vertex_indices\nend_header\n";
  char line[128];
  for (const PointXYZI& p : scan.points_sensor) {
    std::snprintf(line, sizeof line, "%.9g %.9g %.9g %.9g\n", static_cast<double>(p.x), static_cast<double>(p.y),
                  static_cast<double>(p.z), static_cast<double>(p.intensity));
    out += line;
  }
  return out;
}

// x y z as big-endian doubles and intensity as a big-endian uchar (0..255).
std::string BigEndianPly(const Scan& scan) {
  std::string out = "ply\nformat binary_big_endian 1.0\nelement vertex " + std::to_string(scan.size()) +
                    "\nproperty double x\nproperty double y\nproperty double z\nproperty uchar reflectance\n"
                    "end_header\n";
  const auto append_be = [&out](auto value) {
    char bytes[sizeof value];
    std::memcpy(bytes, &value, sizeof value);
    for (size_t i = sizeof value; i > 0; --i) out += bytes[i - 1];
  };
  for (const PointXYZI& p : scan.points_sensor) {
    append_be(static_cast<double>(p.x));
    append_be(static_cast<double>(p.y));
    append_be(static_cast<double>(p.z));
    out += static_cast<char>(static_cast<uint8_t>(std::clamp(p.intensity, 0.f, 1.f) * 255.f));
  }
  return out;
}

Status PlySeeds(const fs::path& out, size_t k, const std::vector<std::string>& files) {
  for (const std::string& file : files) {
    StatusOr<Scan> scan = readers::ReadKittiVelodyneBin(file);
    if (!scan.ok()) return scan.status();
    const Scan first = FirstPoints(*scan, k);
    StatusOr<std::string> le = readers::EncodePlyBinary(readers::PlyColumnsOfScan(first));
    if (!le.ok()) return le.status();
    const std::string stem = Stem(file) + "-first" + std::to_string(first.size());
    MAPSERVER_RETURN_IF_ERROR(Write(out / (stem + "-le.ply"), *le));
    MAPSERVER_RETURN_IF_ERROR(Write(out / (stem + "-ascii.ply"), AsciiPly(first)));
    MAPSERVER_RETURN_IF_ERROR(Write(out / (stem + "-be.ply"), BigEndianPly(first)));
  }
  return Status::Ok();
}

// A sequence folder of KITTI odometry (velodyne/NNNNNN.bin, poses.txt, calib.txt).
struct OdometrySequence {
  std::vector<std::string> scans;
  std::vector<Transform3d> T_velo0_velo;
};

StatusOr<OdometrySequence> OpenSequence(const fs::path& dir) {
  auto cam = readers::ReadKittiOdometryPoses((dir / "poses.txt").string());
  if (!cam.ok()) return cam.status();
  auto calib = readers::ReadKittiOdometryCalib((dir / "calib.txt").string());
  if (!calib.ok()) return calib.status();
  OdometrySequence seq;
  seq.T_velo0_velo = readers::LidarPosesFromCameraPoses(*cam, calib->T_cam0_velo);
  for (size_t i = 0; i < seq.T_velo0_velo.size(); ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "velodyne/%06zu.bin", i);
    if (!fs::exists(dir / name)) break;
    seq.scans.push_back((dir / name).string());
  }
  if (seq.scans.empty()) return NotFoundError(dir.string() + ": no velodyne scans");
  return seq;
}

Status FrameSeeds(const fs::path& out, size_t k, const fs::path& seq_dir, const fs::path& oxts_dir) {
  StatusOr<OdometrySequence> seq = OpenSequence(seq_dir);
  if (!seq.ok()) return seq.status();
  StatusOr<std::vector<readers::OxtsRecord>> oxts = readers::ReadKittiOxtsDir(oxts_dir.string());
  if (!oxts.ok()) return oxts.status();
  for (size_t i = 0; i < seq->scans.size(); ++i) {
    StatusOr<Scan> scan = readers::ReadKittiVelodyneBin(seq->scans[i]);
    if (!scan.ok()) return scan.status();
    const Scan first = FirstPoints(*scan, k);
    v1::ScanFrame frame;
    frame.set_seq(i + 1);
    frame.set_timestamp_s(i < oxts->size() ? (*oxts)[i].timestamp_s : 0.1 * static_cast<double>(i));
    frame.set_point_count(static_cast<uint32_t>(first.size()));
    frame.set_points(std::string(reinterpret_cast<const char*>(first.points_sensor.data()),
                                 first.size() * sizeof(PointXYZI)));
    *frame.mutable_t_odom_base() = proto::TransformToProto(seq->T_velo0_velo[i]);
    *frame.mutable_t_base_sensor() = proto::TransformToProto(Transform3d::Identity());
    // Every other frame also says where it is, as a robot with ground truth would.
    if (i % 2 == 0) *frame.mutable_t_map_sensor() = proto::TransformToProto(seq->T_velo0_velo[i]);
    if (i < oxts->size()) {
      v1::GnssFix* gnss = frame.mutable_gnss();
      gnss->set_lat_deg((*oxts)[i].lat_deg);
      gnss->set_lon_deg((*oxts)[i].lon_deg);
      gnss->set_alt_m((*oxts)[i].alt_m);
      gnss->set_horizontal_stddev_m((*oxts)[i].pos_accuracy_m);
    }
    frame.set_sensor_id("velodyne");
    char name[48];
    std::snprintf(name, sizeof name, "seq00-%06zu-first%zu.frame", i, first.size());
    MAPSERVER_RETURN_IF_ERROR(Write(out / name, frame.SerializeAsString()));
    // The same frame as the client sends it by default (int16, delta coded, zstd).
    StatusOr<EncodedPoints> compact = EncodePoints(first.points_sensor, PointEncoding{});
    if (!compact.ok()) return compact.status();
    frame.set_point_encoding(static_cast<v1::PointEncoding>(static_cast<int>(compact->layout)));
    frame.set_points_compression(static_cast<v1::PointCompression>(static_cast<int>(compact->compression)));
    frame.set_point_step_m(compact->point_step_m);
    frame.set_intensity_step(compact->intensity_step);
    frame.set_points(compact->bytes);
    std::snprintf(name, sizeof name, "seq00-%06zu-first%zu-compact.frame", i, first.size());
    MAPSERVER_RETURN_IF_ERROR(Write(out / name, frame.SerializeAsString()));
  }
  return Status::Ok();
}

// Per-point probabilities from the SemanticKITTI labels next to a scan, certain static without.
std::vector<DynamicProbabilities> ProbabilitiesOf(const fs::path& seq_dir, size_t frame, const Scan& scan) {
  char name[32];
  std::snprintf(name, sizeof name, "labels/%06zu.label", frame);
  auto labels = readers::ReadSemanticKittiLabels((seq_dir / name).string(), scan.size());
  std::vector<DynamicProbabilities> p(scan.size());
  if (!labels.ok()) return p;
  for (size_t i = 0; i < scan.size(); ++i) {
    const DynamicType type = readers::DynamicTypeOfSemanticClass((*labels)[i].semantic_class);
    p[i] = DynamicProbabilities::Normalized(type == DynamicType::kStatic ? 0.8f : 0.1f,
                                            type == DynamicType::kMovable ? 0.8f : 0.1f,
                                            type == DynamicType::kMoving ? 0.8f : 0.1f);
  }
  return p;
}

Status BlockSeeds(const fs::path& out, size_t max_bytes, const fs::path& seq_dir) {
  StatusOr<OdometrySequence> seq = OpenSequence(seq_dir);
  if (!seq.ok()) return seq.status();
  mapping::MapConfig config;  // the engine's defaults, 25 m around the sensor keep it small
  config.max_range_m = 25.0;
  auto map = mapping::MultiClassMap::Create(config);
  if (!map.ok()) return map.status();
  // Twice over the sequence: the second pass meets known cells and breaks some of them.
  for (int pass = 0; pass < 2; ++pass) {
    for (size_t i = 0; i < seq->scans.size(); ++i) {
      StatusOr<Scan> scan = readers::ReadKittiVelodyneBin(seq->scans[i]);
      if (!scan.ok()) return scan.status();
      const std::vector<DynamicProbabilities> p = ProbabilitiesOf(seq_dir, i, *scan);
      mapping::ScanInput input;
      input.points_sensor = scan->points_sensor;
      input.probabilities = p;
      input.T_map_sensor = seq->T_velo0_velo[i];
      (void)(*map)->Integrate(input);
    }
  }
  // Blocks ranked by rich, then known cells; kSeeds of them evenly spaced over the ranking,
  // from the plainest to the richest that fits.
  std::vector<std::pair<size_t, std::string>> blocks;
  MAPSERVER_RETURN_IF_ERROR((*map)->ForEachBlock([&](const mapping::Block& b) {
    std::string bytes = mapping::EncodeBlock(b);
    if (bytes.size() <= max_bytes) blocks.emplace_back(b.rich_cells() * 1000 + b.known_cells(), std::move(bytes));
  }));
  if (blocks.empty()) return NotFoundError(seq_dir.string() + ": no block of at most " + std::to_string(max_bytes) + " bytes");
  std::sort(blocks.begin(), blocks.end());
  constexpr size_t kSeeds = 24;
  for (size_t i = 0; i < kSeeds; ++i) {
    const size_t rank = i * (blocks.size() - 1) / (kSeeds - 1);
    char name[32];
    std::snprintf(name, sizeof name, "block-%02zu.bin", i);
    MAPSERVER_RETURN_IF_ERROR(Write(out / name, blocks[rank].second));
  }
  return Status::Ok();
}

int Usage() {
  std::fprintf(stderr,
               "usage: fuzz_seed_tool pcd OUT K FILE...\n"
               "       fuzz_seed_tool ply OUT K FILE.bin...\n"
               "       fuzz_seed_tool frames OUT K SEQ_DIR OXTS_DIR\n"
               "       fuzz_seed_tool blocks OUT MAX_BYTES SEQ_DIR\n"
               "       fuzz_seed_tool osm OUT GRID MAX_BYTES FILE\n");
  return 2;
}

Status Run(const std::vector<std::string>& args) {
  const std::string& command = args[0];
  const fs::path out = args[1];
  fs::create_directories(out);
  const std::optional<uint64_t> n = ParseCount(args[2]);
  if (!n || *n == 0) return InvalidArgumentError("expected a positive number, got '" + args[2] + "'");
  const std::vector<std::string> rest(args.begin() + 3, args.end());
  if (command == "pcd") return PcdSeeds(out, *n, rest);
  if (command == "ply") return PlySeeds(out, *n, rest);
  if (command == "frames" && rest.size() == 2) return FrameSeeds(out, *n, rest[0], rest[1]);
  if (command == "blocks" && rest.size() == 1) return BlockSeeds(out, *n, rest[0]);
  if (command == "osm" && rest.size() == 2) {
    const std::optional<uint64_t> max_bytes = ParseCount(rest[0]);
    if (!max_bytes) return InvalidArgumentError("expected MAX_BYTES, got '" + rest[0] + "'");
    return OsmTileSeeds(out, static_cast<int>(*n), *max_bytes, rest[1]);
  }
  return InvalidArgumentError("unknown command or wrong arguments: " + command);
}

}  // namespace
}  // namespace mapserver::fuzz

int main(int argc, char** argv) {
  const std::vector<std::string> args(argv + 1, argv + argc);
  if (args.size() < 4) return mapserver::fuzz::Usage();
  const mapserver::Status status = mapserver::fuzz::Run(args);
  if (!status.ok()) {
    std::fprintf(stderr, "fuzz_seed_tool: %s\n", status.ToString().c_str());
    return 1;
  }
  return 0;
}

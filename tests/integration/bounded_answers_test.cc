// Answers stay bounded however large the question, against the real `mapserver` binary with a
// map of real frames (the first frames of kitti-tracking-0000, poses from OXTS, all-static
// estimator) and small limits: a region over +-1e9 m is cut at limits.max_region_cells with a
// page token, and the pages together hold every cell of the map exactly once (JSON, binary and
// gRPC agree); concurrent +-1e9 m reads grow the server's resident memory by a few pages, not by
// the map (the unbounded server grew by 2.7 GB); a costmap larger than limits.max_costmap_cells
// comes in bands of whole rows that stack to the asked grid.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "client/map_client.h"
#include "common/packed_cells.h"
#include "readers/kitti_tracking.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/prometheus_text.h"
#include "tests/testdata/testdata.h"

// After the Eigen-using headers (resolv.h's `_res` macro).
#include <httplib.h>
#include <nlohmann/json.hpp>

namespace mapserver {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

using Clock = std::chrono::steady_clock;
using integration::BinPath;
using integration::RunProcess;
using integration::ServerProcess;
using nlohmann::json;

constexpr char kMapId[] = "kitti";
constexpr int kFrames = 20;
constexpr size_t kMaxRegionCells = 20000;
constexpr size_t kMaxCostmapCells = 100000;
constexpr double kVoxelM = 0.2;  // the server's default voxel size for new maps
constexpr char kHugeBox[] = "-1e9,-1e9,-1e9,1e9,1e9,1e9";
// Concurrent readers of the memory test, and the bound on the growth of the server's RSS they
// may cause. A JSON page is 20000 cells: 0.64 MB packed, ~4.2 MB of JSON text (~210 B per cell,
// measured), and it is written as it is read, one 4096-cell piece (~0.9 MB of text) at a time;
// so even a server that held a whole page per request would need ~3 x 5 MB for 3 readers. The
// rest of the bound is allocator slack: the requests move between the 8 HTTP workers, and each
// worker's glibc malloc arena keeps its peak (measured growth 29-35 MiB, still resident after
// the reads; 1.5 MiB when the server runs with MALLOC_ARENA_MAX=1). 64 MiB is generous, yet 40x
// below the 2.7 GB the unbounded server grew by on such a read.
constexpr int kReaders = 3;
constexpr double kRssBoundMiB = 64.0;

std::string Bearer() { return std::string("Bearer ") + integration::kTestViewerToken; }

// The limits under test; storage flushes are pushed past the test's end so that a background
// flush (RocksDB memtables) cannot move the RSS that the memory test attributes to the reads.
std::string BoundedConfig(const std::string& data_dir) {
  return integration::TestServerConfig(
      data_dir, "\"limits\": {\"max_region_cells\": " + std::to_string(kMaxRegionCells) +
                    ", \"max_costmap_cells\": " + std::to_string(kMaxCostmapCells) +
                    "},\n  \"storage\": {\"flush_interval_s\": 3600},\n  \"dynamics\": {\"estimator\": \"all-static\"}");
}

// A cell's integer index, packed: cell centers sit at (i + 0.5) * voxel, so floor is exact
// despite the float centers. 21 bits per axis hold +-200 km of 0.2 m cells.
uint64_t KeyOf(double x, double y, double z) {
  const auto axis = [](double v) {
    const int64_t i = static_cast<int64_t>(std::floor(v / kVoxelM)) + (int64_t{1} << 20);
    EXPECT_GE(i, 0);
    EXPECT_LT(i, int64_t{1} << 21);
    return static_cast<uint64_t>(i);
  };
  return (axis(x) << 42) | (axis(y) << 21) | axis(z);
}

// Sorts `keys` and says whether any cell came twice.
size_t SortAndCountDuplicates(std::vector<uint64_t>* keys) {
  std::sort(keys->begin(), keys->end());
  size_t duplicates = 0;
  for (size_t i = 1; i < keys->size(); ++i) duplicates += (*keys)[i] == (*keys)[i - 1] ? 1 : 0;
  return duplicates;
}

StatusOr<double> RssMiB(pid_t pid) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(status, line);) {
    if (line.rfind("VmRSS:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;  // kB
  }
  return NotFoundError("VmRSS: not in /proc/" + std::to_string(pid) + "/status");
}

// The `"count":N,"truncated":B[,"next_page_token":"..."]` that close a JSON region answer (after
// its cells), parsed without parsing the megabytes before it.
json RegionTrailer(const std::string& body) {
  const size_t at = body.rfind("],\"count\":");
  if (at == std::string::npos) return json();
  return json::parse("{" + body.substr(at + 2), nullptr, /*allow_exceptions=*/false);
}

class BoundedAnswersTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string tracking_dir = testdata::DataPath("kitti-tracking-0000");
    auto seq = readers::OpenKittiTrackingSequence(tracking_dir);
    ASSERT_TRUE(seq.ok()) << seq.status().ToString();
    auto server = ServerProcess::Start(temp_.path(), BoundedConfig(temp_.File("var")));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    auto admin = MapClient::Connect(server_->grpc_target(), integration::WithToken(integration::kTestAdminToken));
    ASSERT_TRUE(admin.ok());
    // The origin is the OXTS fix of the first scan: the replay refuses a map far from its data.
    const readers::OxtsRecord& fix = seq->oxts.at(static_cast<size_t>(seq->scan_frames.front()));
    MapSpec spec;
    spec.map_id = kMapId;
    spec.origin = Geodetic{fix.lat_deg, fix.lon_deg, fix.alt_m};
    auto created = admin->CreateMap(spec);
    ASSERT_TRUE(created.ok()) << created.status().ToString();
    ASSERT_DOUBLE_EQ(created->voxel_size_m, kVoxelM);
    auto robot_token = admin->RegisterRobot("car1", kMapId, RobotRole::kMapper);
    ASSERT_TRUE(robot_token.ok()) << robot_token.status().ToString();
    auto replay = RunProcess(BinPath("mapctl"),
                             {"replay", tracking_dir, "--robot", "car1", "--map", kMapId, "--count",
                              std::to_string(kFrames), "--quiet", "--server", server_->grpc_target(), "--token",
                              *robot_token},
                             temp_.path(), std::chrono::minutes(2));
    ASSERT_TRUE(replay.ok()) << replay.status().ToString();
    ASSERT_TRUE(replay->exit.ExitedWith(0)) << replay->stdout_text << replay->stderr_text;
    auto viewer = MapClient::Connect(server_->grpc_target(), integration::WithToken(integration::kTestViewerToken));
    ASSERT_TRUE(viewer.ok());
    viewer_ = std::make_unique<MapClient>(std::move(*viewer));
    // The map's version counts integrated scans.
    const auto deadline = Clock::now() + std::chrono::seconds(60);
    uint64_t version = 0;
    while (version < kFrames && Clock::now() < deadline) {
      RegionQuery q;
      q.map_id = kMapId;
      q.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
      if (auto r = viewer_->GetRegion(q); r.ok()) version = r->map_version;
      if (version < kFrames) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ASSERT_EQ(version, static_cast<uint64_t>(kFrames));
    known_cells_ = static_cast<size_t>(Metrics().at(std::string("mapserver_map_known_cells{map=\"") + kMapId + "\"}"));
    // Many pages: the cap must matter for this map.
    ASSERT_GT(known_cells_, 10 * kMaxRegionCells);
  }

  void TearDown() override {
    if (server_ != nullptr) server_->process().Kill();
  }

  httplib::Result Get(const std::string& path) const {
    httplib::Client http("127.0.0.1", server_->http_port());
    http.set_read_timeout(60, 0);
    return http.Get(path, {{"Authorization", Bearer()}});
  }

  std::map<std::string, double> Metrics() const {
    auto answer = Get("/metrics");
    EXPECT_TRUE(answer && answer->status == 200);
    return answer ? testdata::PrometheusSamples(answer->body) : std::map<std::string, double>{};
  }

  static std::string RegionPath(const std::string& box, const std::string& token, bool binary) {
    std::string path = std::string("/api/v1/maps/") + kMapId + "/region?box=" + box;
    if (binary) path += "&format=binary";
    if (!token.empty()) path += "&page_token=" + token;
    return path;
  }

  testdata::TempDir temp_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<MapClient> viewer_;
  size_t known_cells_ = 0;
};

TEST_F(BoundedAnswersTest, RegionOverABillionMetresIsCappedAndPagesThroughEveryCellOnce) {
  const auto start = Clock::now();
  // JSON: the first page holds exactly the cap, says truncated and where to go on.
  std::vector<uint64_t> json_keys;
  std::string json_first_token;
  size_t json_pages = 0;
  for (std::string token;;) {
    auto answer = Get(RegionPath(kHugeBox, token, false));
    ASSERT_TRUE(answer) << "page " << json_pages;
    ASSERT_EQ(answer->status, 200) << answer->body.substr(0, 300);
    const json page = json::parse(answer->body);
    const size_t cells = page["cells"].size();
    ASSERT_EQ(page["count"].get<size_t>(), cells);
    ASSERT_LE(cells, kMaxRegionCells) << "page " << json_pages;
    for (const json& cell : page["cells"]) {
      const json& center = cell["center_m"];
      json_keys.push_back(KeyOf(center[0].get<double>(), center[1].get<double>(), center[2].get<double>()));
    }
    const bool truncated = page["truncated"].get<bool>();
    if (json_pages++ == 0) {
      EXPECT_EQ(cells, kMaxRegionCells);
      ASSERT_TRUE(truncated);
      json_first_token = page["next_page_token"].get<std::string>();
    }
    if (!truncated) {
      EXPECT_FALSE(page.contains("next_page_token"));
      break;
    }
    // A page in the middle is full: the cap cuts, not some other bound.
    EXPECT_EQ(cells, kMaxRegionCells) << "page " << json_pages;
    token = page["next_page_token"].get<std::string>();
    ASSERT_FALSE(token.empty());
    ASSERT_LT(json_pages, 10 * known_cells_ / kMaxRegionCells) << "the pages do not end";
  }
  const double json_s = std::chrono::duration<double>(Clock::now() - start).count();

  // Binary: the same pages as packed cells, the page state in headers.
  std::vector<uint64_t> binary_keys;
  std::string binary_first_token;
  size_t binary_pages = 0;
  for (std::string token;;) {
    auto answer = Get(RegionPath(kHugeBox, token, true));
    ASSERT_TRUE(answer) << "page " << binary_pages;
    ASSERT_EQ(answer->status, 200) << answer->body.substr(0, 300);
    const uint64_t count = std::strtoull(answer->get_header_value("X-Cell-Count").c_str(), nullptr, 10);
    ASSERT_LE(count, kMaxRegionCells);
    auto cells = DecodePackedCells(answer->body, count);
    ASSERT_TRUE(cells.ok()) << cells.status().ToString();
    for (const PackedCell& c : *cells) binary_keys.push_back(KeyOf(c.center_x_m, c.center_y_m, c.center_z_m));
    const std::string truncated = answer->get_header_value("X-Truncated");
    const std::string next = answer->get_header_value("X-Next-Page-Token");
    if (binary_pages++ == 0) {
      EXPECT_EQ(count, kMaxRegionCells);
      ASSERT_EQ(truncated, "true");
      binary_first_token = next;
    }
    if (truncated != "true") {
      EXPECT_EQ(truncated, "false");
      EXPECT_TRUE(next.empty());
      break;
    }
    token = next;
    ASSERT_FALSE(token.empty());
    ASSERT_LT(binary_pages, 10 * known_cells_ / kMaxRegionCells) << "the pages do not end";
  }

  // gRPC, paged by the client: the third transport of the same answer.
  RegionQuery whole;
  whole.map_id = kMapId;
  whole.box_map = {-1e9, -1e9, -1e9, 1e9, 1e9, 1e9};
  auto first = viewer_->GetRegion(whole);
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_EQ(first->cells.size(), kMaxRegionCells);
  EXPECT_TRUE(first->truncated);
  auto region = viewer_->GetWholeRegion(whole);
  ASSERT_TRUE(region.ok()) << region.status().ToString();
  std::vector<uint64_t> grpc_keys;
  for (const PackedCell& c : region->cells) grpc_keys.push_back(KeyOf(c.center_x_m, c.center_y_m, c.center_z_m));

  // Every cell of the map exactly once, and the three transports agree cell by cell (they also
  // cut the first page at the same cell: the same token).
  EXPECT_EQ(SortAndCountDuplicates(&json_keys), 0u);
  EXPECT_EQ(SortAndCountDuplicates(&binary_keys), 0u);
  EXPECT_EQ(SortAndCountDuplicates(&grpc_keys), 0u);
  EXPECT_EQ(json_keys.size(), known_cells_);
  EXPECT_EQ(binary_keys.size(), known_cells_);
  EXPECT_EQ(grpc_keys.size(), known_cells_);
  EXPECT_TRUE(json_keys == binary_keys);
  EXPECT_TRUE(json_keys == grpc_keys);
  EXPECT_EQ(json_pages, binary_pages);
  EXPECT_EQ(json_first_token, binary_first_token);
  std::string grpc_first_token_hex;
  for (const unsigned char b : first->next_page_token) {
    static constexpr char kHex[] = "0123456789abcdef";
    grpc_first_token_hex += kHex[b >> 4];
    grpc_first_token_hex += kHex[b & 0xfu];
  }
  EXPECT_EQ(json_first_token, grpc_first_token_hex);

  // A token continues only the request that returned it: another box is refused, naming it.
  for (const bool binary : {false, true}) {
    auto refused = Get(RegionPath("-50,-50,-5,50,50,5", json_first_token, binary));
    ASSERT_TRUE(refused);
    EXPECT_EQ(refused->status, 400) << refused->body;
    const json error = json::parse(refused->body, nullptr, false);
    ASSERT_TRUE(error.contains("error")) << refused->body;
    EXPECT_EQ(error["error"]["message"].get<std::string>().rfind("page_token", 0), 0u) << refused->body;
  }
  std::printf(
      "region over +-1e9 m of %d real frames (%zu known cells, cap %zu): %zu JSON pages (%.1f s), %zu binary "
      "pages, gRPC %zu cells; every cell once in each; test body took %.1f s\n",
      kFrames, known_cells_, kMaxRegionCells, json_pages, json_s, binary_pages, region->cells.size(),
      std::chrono::duration<double>(Clock::now() - start).count());
}

TEST_F(BoundedAnswersTest, ConcurrentBillionMetreRegionReadsGrowTheServerRssByLittle) {
#if defined(__SANITIZE_ADDRESS__)
  // The server is built like this test: ASan's quarantine keeps freed memory resident, so its
  // RSS says nothing about what the answers hold. The release build measures it.
  GTEST_SKIP() << "RSS is not meaningful under AddressSanitizer";
#endif
  const pid_t pid = server_->process().pid();
  auto before = RssMiB(pid);
  ASSERT_TRUE(before.ok()) << before.status().ToString();

  // The RSS while the readers run, sampled every 5 ms.
  std::atomic<bool> reading{true};
  std::atomic<double> peak{*before};
  std::thread sampler([&] {
    while (reading) {
      if (auto rss = RssMiB(pid); rss.ok() && *rss > peak) peak = *rss;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  });

  // Each reader pages through the whole +-1e9 m box as JSON (the costliest form per cell).
  struct Reader {
    size_t pages = 0;
    size_t cells = 0;
    size_t largest_page = 0;
    size_t bytes = 0;
    std::string error;
  };
  std::vector<Reader> readers(kReaders);
  const auto start = Clock::now();
  std::vector<std::thread> threads;
  for (Reader& r : readers) {
    threads.emplace_back([this, &reader = r] {
      for (std::string token;;) {
        auto answer = Get(RegionPath(kHugeBox, token, false));
        if (!answer || answer->status != 200) {
          reader.error = answer ? answer->body.substr(0, 300) : "no answer";
          return;
        }
        const json trailer = RegionTrailer(answer->body);
        if (!trailer.is_object() || !trailer.contains("count")) {
          reader.error = "no trailer: " + answer->body.substr(answer->body.size() - std::min<size_t>(300, answer->body.size()));
          return;
        }
        const size_t count = trailer["count"].get<size_t>();
        ++reader.pages;
        reader.cells += count;
        reader.bytes += answer->body.size();
        reader.largest_page = std::max(reader.largest_page, count);
        if (!trailer["truncated"].get<bool>()) return;
        token = trailer["next_page_token"].get<std::string>();
        if (reader.pages > 10 * known_cells_ / kMaxRegionCells) {
          reader.error = "the pages do not end";
          return;
        }
      }
    });
  }
  for (std::thread& thread : threads) thread.join();
  const double read_s = std::chrono::duration<double>(Clock::now() - start).count();
  reading = false;
  sampler.join();
  auto after = RssMiB(pid);
  ASSERT_TRUE(after.ok());

  for (const Reader& reader : readers) {
    EXPECT_TRUE(reader.error.empty()) << reader.error;
    // Each really read the whole map, a page at a time.
    EXPECT_EQ(reader.cells, known_cells_);
    EXPECT_LE(reader.largest_page, kMaxRegionCells);
  }
  const double growth = peak.load() - *before;
  std::printf(
      "server RSS around %d concurrent JSON readers of +-1e9 m (%zu pages, %.0f MB of JSON each, %.1f s): before "
      "%.1f MiB, peak %.1f MiB, after %.1f MiB; growth %.1f MiB (bound %.0f MiB; the map holds %zu cells)\n",
      kReaders, readers[0].pages, static_cast<double>(readers[0].bytes) / 1e6, read_s, *before, peak.load(), *after,
      growth, kRssBoundMiB, known_cells_);
  EXPECT_LT(growth, kRssBoundMiB);
  EXPECT_LT(*after - *before, kRssBoundMiB);
}

// One band of a costmap answer (JSON).
struct Band {
  uint32_t width = 0, height = 0, first_row = 0, total_height = 0;
  double origin_x_m = 0.0, origin_y_m = 0.0;
  bool truncated = false;
  std::string next_page_token;
  std::vector<uint8_t> occupancy, dominant_type;
};

TEST_F(BoundedAnswersTest, LargeCostmapsComeInBandsOfRowsThatStackToTheGrid) {
  // 128 m x 128 m at 0.25 m: 512 x 512 = 262144 cells, beyond the limit of 100000, so bands of
  // floor(100000 / 512) = 195 rows. Binary fractions keep every band edge exact.
  constexpr double kMin = -64.0, kMax = 64.0, kResolution = 0.25;
  constexpr uint32_t kSide = 512;
  const std::string base = std::string("/api/v1/maps/") + kMapId + "/costmap?z=-1,2&resolution=0.25";
  const auto get_band = [&](const std::string& box, const std::string& token, Band* band) {
    auto answer = Get(base + "&box=" + box + (token.empty() ? "" : "&page_token=" + token));
    ASSERT_TRUE(answer);
    ASSERT_EQ(answer->status, 200) << answer->body.substr(0, 300);
    const json j = json::parse(answer->body);
    band->width = j["width"];
    band->height = j["height"];
    band->first_row = j["first_row"];
    band->total_height = j["total_height"];
    band->origin_x_m = j["origin_m"][0];
    band->origin_y_m = j["origin_m"][1];
    band->truncated = j["truncated"];
    band->next_page_token = j.value("next_page_token", "");
    band->occupancy = j["occupancy"].get<std::vector<uint8_t>>();
    band->dominant_type = j["dominant_type"].get<std::vector<uint8_t>>();
    ASSERT_EQ(band->occupancy.size(), static_cast<size_t>(band->width) * band->height);
    ASSERT_EQ(band->dominant_type.size(), band->occupancy.size());
  };

  std::vector<Band> bands;
  std::vector<uint8_t> occupancy, dominant;
  for (std::string token;;) {
    Band band;
    get_band("-64,-64,64,64", token, &band);
    if (HasFatalFailure()) return;
    // Whole rows, within the limit, continuing where the previous band ended.
    EXPECT_EQ(band.width, kSide);
    EXPECT_EQ(band.total_height, kSide);
    EXPECT_LE(static_cast<size_t>(band.width) * band.height, kMaxCostmapCells);
    EXPECT_EQ(band.first_row, bands.empty() ? 0u : bands.back().first_row + bands.back().height);
    EXPECT_DOUBLE_EQ(band.origin_x_m, kMin);
    EXPECT_DOUBLE_EQ(band.origin_y_m, kMin + band.first_row * kResolution);
    occupancy.insert(occupancy.end(), band.occupancy.begin(), band.occupancy.end());
    dominant.insert(dominant.end(), band.dominant_type.begin(), band.dominant_type.end());
    bands.push_back(band);
    if (!band.truncated) break;
    ASSERT_FALSE(band.next_page_token.empty());
    token = band.next_page_token;
    ASSERT_LT(bands.size(), 10u) << "the bands do not end";
  }
  ASSERT_EQ(bands.size(), 3u);  // 195 + 195 + 122 rows
  EXPECT_EQ(bands[0].height, 195u);
  EXPECT_EQ(bands[0].first_row + bands[0].height + bands[1].height + bands[2].height, kSide);
  EXPECT_TRUE(bands.back().next_page_token.empty());
  ASSERT_EQ(occupancy.size(), static_cast<size_t>(kSide) * kSide);

  // The stack is the asked grid: what gRPC's client assembles from its bands, and, band by
  // band, what a request of just that band's rows answers (which fits the limit in one piece).
  CostmapQuery query;
  query.map_id = kMapId;
  query.min_x_m = kMin;
  query.min_y_m = kMin;
  query.max_x_m = kMax;
  query.max_y_m = kMax;
  query.z_min_m = -1.0;
  query.z_max_m = 2.0;
  query.resolution_m = kResolution;
  auto grpc = viewer_->GetCostmap(query);
  ASSERT_TRUE(grpc.ok()) << grpc.status().ToString();
  EXPECT_EQ(grpc->width, kSide);
  EXPECT_EQ(grpc->height, kSide);
  EXPECT_TRUE(grpc->occupancy == occupancy);
  EXPECT_TRUE(grpc->dominant_type == dominant);
  const Band& middle = bands[1];
  Band direct;
  char box[128];
  std::snprintf(box, sizeof(box), "-64,%.17g,64,%.17g", middle.origin_y_m, middle.origin_y_m + middle.height * kResolution);
  get_band(box, "", &direct);
  if (HasFatalFailure()) return;
  EXPECT_FALSE(direct.truncated);
  EXPECT_EQ(direct.height, middle.height);
  EXPECT_TRUE(direct.occupancy == middle.occupancy);
  EXPECT_TRUE(direct.dominant_type == middle.dominant_type);
  size_t occupied = 0, observed = 0;
  for (const uint8_t o : occupancy) {
    observed += o != kCostmapUnknown ? 1 : 0;
    occupied += o != kCostmapUnknown && o >= 50 ? 1 : 0;
  }
  // The real scans are in it: the comparison above compares content, not empty grids.
  EXPECT_GT(occupied, 1000u);

  // A band is whole rows, so a row wider than the limit cannot be answered: refused, naming
  // the box (105000 cells of 0.2 m).
  auto wide = Get(std::string("/api/v1/maps/") + kMapId + "/costmap?box=-10000,0,11000,1&z=-1,2");
  ASSERT_TRUE(wide);
  EXPECT_EQ(wide->status, 400) << wide->body;
  const json wide_error = json::parse(wide->body, nullptr, false);
  ASSERT_TRUE(wide_error.contains("error")) << wide->body;
  const std::string wide_message = wide_error["error"]["message"].get<std::string>();
  EXPECT_EQ(wide_message.rfind("box", 0), 0u) << wide_message;
  EXPECT_NE(wide_message.find("limits.max_costmap_cells"), std::string::npos) << wide_message;
  // And a band's token continues only its own grid.
  auto foreign = Get(base + "&box=-32,-32,32,32&page_token=" + bands[0].next_page_token);
  ASSERT_TRUE(foreign);
  EXPECT_EQ(foreign->status, 400) << foreign->body;
  EXPECT_NE(foreign->body.find("page_token"), std::string::npos) << foreign->body;
  std::printf(
      "costmap 512 x 512 at 0.25 m over real frames (limit %zu cells): bands of %u, %u, %u rows, %zu observed and "
      "%zu occupied columns; a %s\n",
      kMaxCostmapCells, bands[0].height, bands[1].height, bands[2].height, observed, occupied,
      ("105000-cell row: 400 \"" + wide_message.substr(0, 60) + "...\"").c_str());
}

}  // namespace
}  // namespace mapserver

// `mapeval osm`: OSM localization (thesis ch. 3.5) on the real Karlsruhe extract with the real
// KITTI drive 2011_09_30_drive_0028 (OXTS GPS as ground truth) and SYNTHETIC classified scans:
// ours vs Dist2Street vs chamfer (OpenSlamLike), tracking and global localization, classification
// error rates (Fig. 3.6) and an off-road variant (ch. 3.5.5); error-over-time PNGs (Fig. 3.5).
#pragma once

#include <string>
#include <vector>

namespace mapserver::eval {

struct OsmCommandOptions {
  std::string data_dir;
  std::string osm_file;   // empty: <data_dir>/osm/OSM_2011_09_30_drive_0028_small.xml
  std::string oxts_dir;   // empty: <data_dir>/gps/kitti_raw_oxts/2011_09_30_drive_0028_oxts
  // The roads the sensor model weighs against (issue 20: sidewalk robots): vehicle, foot or both.
  std::string layer = "vehicle";
  std::string trajectory_format = "oxts";  // or "csv-enu" (readers/enu_trajectory_csv.h)
  std::string png_dir = ".";
  int runs = 10;
  int threads = 2;
  size_t max_frames = 0;  // 0: the whole drive
  std::vector<double> error_rates = {0.0, 0.1, 0.2, 0.3};
  double offroad_offset_m = 8.0;
  bool global = true;
  int update_stride = 1;
  double field_resolution_m = 0.5;
  bool quick = false;     // 2 runs, the first 1000 frames, error rates 0 and 0.2
  bool tracking = true;
  std::vector<std::string> methods = {"ours", "dist2street", "chamfer"};
  bool offroad = true;
  // Sensor model overrides (< 0: the ParticleFilterOptions defaults).
  double road_coeff = -1.0;
  double nonroad_coeff = -1.0;
  int max_cells = -1;
  double global_radius_m = -1.0;
  double global_offset_m = 0.0;  // OsmRunOptions::global_offset_m
  int global_particles = -1;
  int shrink = -1;
  double temper = -1.0;  // ParticleFilterOptions::unconverged_likelihood_scale
  // Global start: "disc" (global_radius_m around the true first pose, its centre global_offset_m
  // away) or "bbox" (anywhere in the road network's bounding box).
  std::string start = "disc";
  // The adaptive start (AdaptiveStartOptions); < 0: the filter's defaults.
  int kld = -1;                        // 0/1: KLD-sampling off/on
  double init_road_distance_m = -1.0;  // 0: particles anywhere, not only near roads
  int cell_budget = -1;                // 0: every update weighs max_cells cells
  double road_aligned_fraction = -1.0;  // of the start particles along the closest road
  int update_every = -1;                // AdaptiveStartOptions::unconverged_update_every
  // > 0: instead of --trajectory, a SYNTHETIC route of this length on the --layer roads (foot:
  // the foot network, else the vehicle roads), followed at synthetic_speed_mps (SyntheticRouteDrive).
  double synthetic_route_m = 0.0;
  double synthetic_speed_mps = -1.0;  // < 0: 1.4 on foot, 8 by vehicle
  int synthetic_seed = 1;
};

// Prints the report (JSON with as_json); returns the process exit code.
int RunOsmCommand(OsmCommandOptions options, bool as_json);

}  // namespace mapserver::eval

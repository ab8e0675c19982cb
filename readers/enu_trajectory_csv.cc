#include "readers/enu_trajectory_csv.h"

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

namespace mapserver::readers {
namespace {

// Comma-separated finite numbers of `text`; false when any field is not one.
bool ParseNumbers(const std::string& text, std::vector<double>* out) {
  out->clear();
  std::stringstream fields(text);
  std::string field;
  while (std::getline(fields, field, ',')) {
    char* end = nullptr;
    const double v = std::strtod(field.c_str(), &end);
    while (end != nullptr && (*end == ' ' || *end == '\t' || *end == '\r')) ++end;
    if (end == field.c_str() || end == nullptr || *end != '\0' || !std::isfinite(v)) return false;
    out->push_back(v);
  }
  return true;
}

}  // namespace

constexpr const char* kPlanarHeader = "t_s,x_east_m,y_north_m,yaw_rad";
constexpr const char* kPoseHeader = "t_s,x_m,y_m,z_m,qx,qy,qz,qw";

StatusOr<PoseCsv> ReadPoseCsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) return NotFoundError(path + ": cannot open");
  PoseCsv out;
  bool planar = false, have_header = false;
  std::string line;
  std::vector<double> v;
  for (size_t number = 1; std::getline(in, line); ++number) {
    const std::string where = path + ":" + std::to_string(number) + ": ";
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    if (line[0] == '#') {
      const size_t at = line.find("origin:");
      if (at == std::string::npos) continue;
      if (!ParseNumbers(line.substr(at + 7), &v) || v.size() != 3 || std::abs(v[0]) > 90.0 || std::abs(v[1]) > 180.0) {
        return InvalidArgumentError(where + "expected '# origin: LAT, LON, ALT' (degrees, degrees, metres)");
      }
      out.origin = PoseCsv::Origin{v[0], v[1], v[2]};
      continue;
    }
    if (!have_header) {
      if (line != kPlanarHeader && line != kPoseHeader) {
        return InvalidArgumentError(where + "expected the header " + kPlanarHeader + " or " + kPoseHeader);
      }
      planar = line == kPlanarHeader;
      have_header = true;
      continue;
    }
    const size_t columns = planar ? 4 : 8;
    if (!ParseNumbers(line, &v) || v.size() != columns) {
      return InvalidArgumentError(where + "expected " + std::to_string(columns) + " finite numbers");
    }
    if (!out.rows.empty() && !(v[0] > out.rows.back().t_s)) return InvalidArgumentError(where + "t_s must increase");
    PoseCsvRow row;
    row.t_s = v[0];
    if (planar) {
      row.position_m = Eigen::Vector3d(v[1], v[2], 0.0);
      row.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(v[3], Eigen::Vector3d::UnitZ()));
      row.yaw_rad = v[3];
    } else {
      row.position_m = Eigen::Vector3d(v[1], v[2], v[3]);
      const Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
      if (q.norm() < 0.5) return InvalidArgumentError(where + "qx, qy, qz, qw: expected a unit quaternion");
      row.rotation = q.normalized();
      const Eigen::Vector3d forward = row.rotation * Eigen::Vector3d::UnitX();
      row.yaw_rad = std::atan2(forward.y(), forward.x());
    }
    out.rows.push_back(row);
  }
  if (!have_header) return InvalidArgumentError(path + ": no header " + kPlanarHeader + " or " + kPoseHeader);
  return out;
}

StatusOr<EnuTrajectory> ReadEnuTrajectoryCsv(const std::string& path) {
  StatusOr<PoseCsv> csv = ReadPoseCsv(path);
  if (!csv.ok()) return csv.status();
  if (!csv->origin) return InvalidArgumentError(path + ": no '# origin: LAT, LON, ALT' line (the georeference)");
  EnuTrajectory out;
  out.origin_lat_deg = csv->origin->lat_deg;
  out.origin_lon_deg = csv->origin->lon_deg;
  out.origin_alt_m = csv->origin->alt_m;
  for (const PoseCsvRow& row : csv->rows) {
    out.poses.push_back({row.t_s, row.position_m.x(), row.position_m.y(), row.yaw_rad});
  }
  return out;
}

}  // namespace mapserver::readers

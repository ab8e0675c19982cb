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

StatusOr<EnuTrajectory> ReadEnuTrajectoryCsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) return NotFoundError(path + ": cannot open");
  EnuTrajectory out;
  bool have_origin = false, have_header = false;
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
      out.origin_lat_deg = v[0];
      out.origin_lon_deg = v[1];
      out.origin_alt_m = v[2];
      have_origin = true;
      continue;
    }
    if (!have_header) {
      if (line != "t_s,x_east_m,y_north_m,yaw_rad") {
        return InvalidArgumentError(where + "expected the header t_s,x_east_m,y_north_m,yaw_rad");
      }
      have_header = true;
      continue;
    }
    if (!ParseNumbers(line, &v) || v.size() != 4) return InvalidArgumentError(where + "expected 4 finite numbers");
    if (!out.poses.empty() && !(v[0] > out.poses.back().t_s)) {
      return InvalidArgumentError(where + "t_s must increase");
    }
    out.poses.push_back({v[0], v[1], v[2], v[3]});
  }
  if (!have_origin) return InvalidArgumentError(path + ": no '# origin: LAT, LON, ALT' line (the georeference)");
  if (!have_header) return InvalidArgumentError(path + ": no header t_s,x_east_m,y_north_m,yaw_rad");
  return out;
}

}  // namespace mapserver::readers

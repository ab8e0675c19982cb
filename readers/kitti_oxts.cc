#include "readers/kitti_oxts.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "readers/file_util.h"

namespace mapserver::readers {
namespace {

constexpr double kEarthRadiusM = 6378137.0;

// Digits [pos, pos+n) of `text` as an integer, or -1.
int DigitsAt(std::string_view text, size_t pos, size_t n) {
  if (pos + n > text.size()) return -1;
  int v = 0;
  for (size_t i = pos; i < pos + n; ++i) {
    if (text[i] < '0' || text[i] > '9') return -1;
    v = v * 10 + (text[i] - '0');
  }
  return v;
}

}  // namespace

StatusOr<double> ParseKittiTimestamp(std::string_view text, const std::string& name, size_t line,
                                     uint64_t offset) {
  // Layout: YYYY-MM-DD hh:mm:ss[.f...]
  auto bad = [&](size_t at, const std::string& what) -> Status {
    return ErrorAtLine(StatusCode::kInvalidArgument, name, line, offset + at,
                       "bad time stamp '" + std::string(text.substr(0, 40)) + "': " + what);
  };
  if (text.size() < 19) return bad(std::min<size_t>(text.size(), 19), "too short");
  const int year = DigitsAt(text, 0, 4);
  const int month = DigitsAt(text, 5, 2);
  const int day = DigitsAt(text, 8, 2);
  const int hour = DigitsAt(text, 11, 2);
  const int minute = DigitsAt(text, 14, 2);
  const int second = DigitsAt(text, 17, 2);
  if (year < 0 || text[4] != '-' || month < 0 || text[7] != '-' || day < 0) {
    return bad(0, "expected YYYY-MM-DD");
  }
  if ((text[10] != ' ' && text[10] != 'T') || hour < 0 || text[13] != ':' || minute < 0 ||
      text[16] != ':' || second < 0) {
    return bad(11, "expected hh:mm:ss");
  }
  const std::chrono::year_month_day ymd{std::chrono::year{year},
                                        std::chrono::month{static_cast<unsigned>(month)},
                                        std::chrono::day{static_cast<unsigned>(day)}};
  if (!ymd.ok()) return bad(0, "no such date");
  if (hour > 23 || minute > 59 || second > 60) return bad(11, "time of day out of range");
  double fraction = 0.0;
  if (text.size() > 19) {
    if (text[19] != '.') return bad(19, "expected '.' before the fraction");
    double scale = 0.1;
    for (size_t i = 20; i < text.size(); ++i) {
      if (text[i] < '0' || text[i] > '9') return bad(i, "non-digit in the fraction");
      fraction += scale * (text[i] - '0');
      scale *= 0.1;
    }
  }
  const auto days = std::chrono::sys_days{ymd}.time_since_epoch().count();
  const int64_t whole_s = static_cast<int64_t>(days) * 86400 + hour * 3600 + minute * 60 + second;
  return static_cast<double>(whole_s) + fraction;
}

StatusOr<std::vector<double>> ReadKittiTimestamps(const std::string& path) {
  StatusOr<std::string> content = ReadFileToString(path);
  if (!content.ok()) return content.status();
  using Result = StatusOr<std::vector<double>>;
  return GuardExceptions<Result>(path, [&]() -> Result {
    std::vector<double> times;
    for (const TextLine& line : SplitLines(*content)) {
      const std::vector<TextToken> tokens = line.Tokens();
      if (tokens.empty()) continue;
      if (tokens.size() != 2) {
        return ErrorAtLine(line.has_newline ? StatusCode::kInvalidArgument : StatusCode::kDataLoss,
                           path, line.number, line.offset,
                           "expected 'YYYY-MM-DD hh:mm:ss.fffffffff'");
      }
      // Date and time are separated by blanks; rebuild the canonical form for the parser.
      const std::string joined = std::string(tokens[0].text) + " " + std::string(tokens[1].text);
      StatusOr<double> t = ParseKittiTimestamp(joined, path, line.number, tokens[0].offset);
      if (!t.ok()) return t.status();
      times.push_back(*t);
    }
    return times;
  });
}

StatusOr<OxtsRecord> ParseOxtsLine(std::string_view content, const std::string& name) {
  return GuardExceptions<StatusOr<OxtsRecord>>(name, [&]() -> StatusOr<OxtsRecord> {
    const std::vector<TextLine> lines = SplitLines(content);
    const TextLine* data_line = nullptr;
    for (const TextLine& line : lines) {
      if (line.IsBlank()) continue;
      if (data_line != nullptr) {
        return ErrorAtLine(StatusCode::kInvalidArgument, name, line.number, line.offset,
                           "more than one OXTS line");
      }
      data_line = &line;
    }
    if (data_line == nullptr) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, content.size(), "empty OXTS file");
    }
    const std::vector<TextToken> tokens = data_line->Tokens();
    std::vector<double> v;
    MAPSERVER_RETURN_IF_ERROR(ParseDoublesOfLine(name, *data_line, tokens, kOxtsValuesPerLine, &v));
    OxtsRecord r;
    double* const doubles[] = {
        &r.lat_deg,   &r.lon_deg,   &r.alt_m,     &r.roll_rad,  &r.pitch_rad, &r.yaw_rad,
        &r.vn_mps,    &r.ve_mps,    &r.vf_mps,    &r.vl_mps,    &r.vu_mps,    &r.ax_mps2,
        &r.ay_mps2,   &r.az_mps2,   &r.af_mps2,   &r.al_mps2,   &r.au_mps2,   &r.wx_radps,
        &r.wy_radps,  &r.wz_radps,  &r.wf_radps,  &r.wl_radps,  &r.wu_radps,  &r.pos_accuracy_m,
        &r.vel_accuracy_mps};
    static_assert(std::size(doubles) == 25);
    for (size_t i = 0; i < std::size(doubles); ++i) *doubles[i] = v[i];
    int* const ints[] = {&r.navstat, &r.numsats, &r.posmode, &r.velmode, &r.orimode};
    for (size_t i = 0; i < std::size(ints); ++i) {
      const double x = v[std::size(doubles) + i];
      if (!(std::abs(x) < 1e9) || x != std::round(x)) {
        return ErrorAtLine(StatusCode::kInvalidArgument, name, data_line->number,
                           tokens[std::size(doubles) + i].offset,
                           "field " + std::to_string(std::size(doubles) + i + 1) +
                               " must be an integer");
      }
      *ints[i] = static_cast<int>(x);
    }
    return r;
  });
}

StatusOr<std::vector<OxtsRecord>> ReadKittiOxtsDir(const std::string& dir) {
  StatusOr<std::vector<double>> times = ReadKittiTimestamps(dir + "/timestamps.txt");
  if (!times.ok()) return times.status();
  using Result = StatusOr<std::vector<OxtsRecord>>;
  return GuardExceptions<Result>(dir, [&]() -> Result {
    std::vector<OxtsRecord> records;
    records.reserve(times->size());
    for (size_t i = 0; i < times->size(); ++i) {
      char file[32];
      std::snprintf(file, sizeof(file), "/data/%010zu.txt", i);
      const std::string path = dir + file;
      StatusOr<std::string> content = ReadFileToString(path);
      if (!content.ok()) return content.status();
      StatusOr<OxtsRecord> record = ParseOxtsLine(*content, path);
      if (!record.ok()) return record.status();
      record->timestamp_s = (*times)[i];
      records.push_back(*record);
    }
    return records;
  });
}

double OxtsMercatorScale(double lat_deg) { return std::cos(lat_deg * std::numbers::pi / 180.0); }

Transform3d OxtsToWorldPose(const OxtsRecord& r, double mercator_scale) {
  const double pi = std::numbers::pi;
  const double tx = mercator_scale * r.lon_deg * pi * kEarthRadiusM / 180.0;
  const double ty = mercator_scale * kEarthRadiusM * std::log(std::tan((90.0 + r.lat_deg) * pi / 360.0));
  const double tz = r.alt_m;
  Transform3d T = Transform3d::Identity();
  T.linear() = (Eigen::AngleAxisd(r.yaw_rad, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(r.pitch_rad, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(r.roll_rad, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(tx, ty, tz);
  return T;
}

OxtsPoses OxtsToPoses(const std::vector<OxtsRecord>& records) {
  OxtsPoses poses;
  if (records.empty()) return poses;
  poses.mercator_scale = OxtsMercatorScale(records.front().lat_deg);
  poses.T_world_imu.reserve(records.size());
  poses.T_imu0_imu.reserve(records.size());
  for (const OxtsRecord& r : records) poses.T_world_imu.push_back(OxtsToWorldPose(r, poses.mercator_scale));
  const Transform3d T_imu0_world = poses.T_world_imu.front().inverse();
  for (const Transform3d& T : poses.T_world_imu) poses.T_imu0_imu.push_back(T_imu0_world * T);
  return poses;
}

std::vector<Transform3d> VelodynePosesFromImuPoses(const std::vector<Transform3d>& T_w_imu,
                                                   const Transform3d& T_velo_imu) {
  // Tr_imu_to_velo is rounded in the file; invert the full matrix rather than transposing.
  Transform3d T_imu_velo;
  T_imu_velo.matrix() = T_velo_imu.matrix().inverse();
  std::vector<Transform3d> T_w_velo;
  T_w_velo.reserve(T_w_imu.size());
  for (const Transform3d& T : T_w_imu) T_w_velo.push_back(T * T_imu_velo);
  return T_w_velo;
}

}  // namespace mapserver::readers

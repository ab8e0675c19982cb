#include "readers/kitti_calib.h"

#include "readers/file_util.h"

namespace mapserver::readers {

StatusOr<const KittiCalibEntry*> KittiKeyValues::Find(const std::vector<std::string_view>& keys,
                                                      size_t count) const {
  for (std::string_view key : keys) {
    const auto it = entries.find(key);
    if (it == entries.end()) continue;
    const KittiCalibEntry& entry = it->second;
    if (!entry.parse_status.ok()) return entry.parse_status;
    if (entry.values.size() != count) {
      // Too few numbers on an unterminated last line: the file was cut there.
      const bool cut = entry.values.size() < count && entry.line == num_lines && !ends_with_newline;
      return ErrorAtLine(cut ? StatusCode::kDataLoss : StatusCode::kInvalidArgument,
                         path, entry.line, entry.offset,
                         "key '" + std::string(key) + "' has " +
                             std::to_string(entry.values.size()) + " values, expected " +
                             std::to_string(count));
    }
    return &entry;
  }
  std::string names;
  for (std::string_view key : keys) names += (names.empty() ? "'" : " or '") + std::string(key) + "'";
  return ErrorAtOffset(StatusCode::kInvalidArgument, path, size_bytes,
                       "missing key " + names + " (searched all " + std::to_string(num_lines) +
                           " lines up to the end of the file)");
}

StatusOr<KittiKeyValues> ParseKittiKeyValues(std::string_view content, const std::string& name) {
  return GuardExceptions<StatusOr<KittiKeyValues>>(name, [&]() -> StatusOr<KittiKeyValues> {
    KittiKeyValues kv;
    kv.path = name;
    kv.size_bytes = content.size();
    const std::vector<TextLine> lines = SplitLines(content);
    kv.num_lines = lines.size();
    kv.ends_with_newline = content.empty() || content.back() == '\n';
    for (const TextLine& line : lines) {
      std::vector<TextToken> tokens = line.Tokens();
      if (tokens.empty()) continue;
      std::string_view key = tokens.front().text;
      std::vector<TextToken> value_tokens(tokens.begin() + 1, tokens.end());
      // "KEY:" or "KEY :" or "KEY".
      if (key.back() == ':') {
        key.remove_suffix(1);
      } else if (!value_tokens.empty() && value_tokens.front().text == ":") {
        value_tokens.erase(value_tokens.begin());
      }
      if (key.empty() || ParseDouble(key)) {
        return ErrorAtLine(StatusCode::kInvalidArgument, name, line.number, tokens.front().offset,
                           "line does not start with a key");
      }
      if (kv.entries.find(key) != kv.entries.end()) {
        return ErrorAtLine(StatusCode::kInvalidArgument, name, line.number, tokens.front().offset,
                           "key '" + std::string(key) + "' appears twice");
      }
      KittiCalibEntry entry;
      entry.line = line.number;
      entry.offset = tokens.front().offset;
      entry.parse_status = ParseDoublesOfLine(name, line, value_tokens, 0, &entry.values);
      kv.entries.emplace(std::string(key), std::move(entry));
    }
    return kv;
  });
}

StatusOr<KittiKeyValues> ReadKittiKeyValueFile(const std::string& path) {
  StatusOr<std::string> content = ReadFileToString(path);
  if (!content.ok()) return content.status();
  return ParseKittiKeyValues(*content, path);
}

Matrix34d Matrix34FromRowMajor(const std::vector<double>& v) {
  Matrix34d m = Matrix34d::Zero();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) m(r, c) = v.at(static_cast<size_t>(r * 4 + c));
  }
  return m;
}

Eigen::Matrix3d Matrix3FromRowMajor(const std::vector<double>& v) {
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m(r, c) = v.at(static_cast<size_t>(r * 3 + c));
  }
  return m;
}

namespace {

Transform3d TransformFromEntry(const KittiCalibEntry& entry) {
  Transform3d T = Transform3d::Identity();
  T.matrix().topRows<3>() = Matrix34FromRowMajor(entry.values);
  return T;
}

}  // namespace

Eigen::Affine3d KittiCalib::T_rect_velo() const {
  Eigen::Affine3d R = Eigen::Affine3d::Identity();
  R.linear() = R_rect_cam0;
  return R * Eigen::Affine3d(T_cam0_velo.matrix());
}

Eigen::Affine3d KittiCalib::T_velo_rect() const { return T_rect_velo().inverse(); }

StatusOr<KittiCalib> ParseKittiCalib(std::string_view content, const std::string& name) {
  return GuardExceptions<StatusOr<KittiCalib>>(name, [&]() -> StatusOr<KittiCalib> {
    StatusOr<KittiKeyValues> kv = ParseKittiKeyValues(content, name);
    if (!kv.ok()) return kv.status();
    KittiCalib calib;
    static constexpr std::string_view kPKeys[4] = {"P0", "P1", "P2", "P3"};
    for (size_t i = 0; i < 4; ++i) {
      StatusOr<const KittiCalibEntry*> p = kv->Find({kPKeys[i]}, 12);
      if (!p.ok()) return p.status();
      calib.P[i] = Matrix34FromRowMajor((*p)->values);
    }
    StatusOr<const KittiCalibEntry*> r = kv->Find({"R0_rect", "R_rect"}, 9);
    if (!r.ok()) return r.status();
    calib.R_rect_cam0 = Matrix3FromRowMajor((*r)->values);
    StatusOr<const KittiCalibEntry*> tr = kv->Find({"Tr_velo_to_cam", "Tr_velo_cam"}, 12);
    if (!tr.ok()) return tr.status();
    calib.T_cam0_velo = TransformFromEntry(**tr);
    if (kv->Has("Tr_imu_to_velo") || kv->Has("Tr_imu_velo")) {
      StatusOr<const KittiCalibEntry*> imu = kv->Find({"Tr_imu_to_velo", "Tr_imu_velo"}, 12);
      if (!imu.ok()) return imu.status();
      calib.T_velo_imu = TransformFromEntry(**imu);
    }
    return calib;
  });
}

StatusOr<KittiCalib> ReadKittiCalib(const std::string& path) {
  StatusOr<std::string> content = ReadFileToString(path);
  if (!content.ok()) return content.status();
  return ParseKittiCalib(*content, path);
}

}  // namespace mapserver::readers

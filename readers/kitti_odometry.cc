#include "readers/kitti_odometry.h"

#include "readers/file_util.h"

namespace mapserver::readers {

StatusOr<std::vector<Transform3d>> ParseKittiOdometryPoses(std::string_view content,
                                                           const std::string& name) {
  using Result = StatusOr<std::vector<Transform3d>>;
  return GuardExceptions<Result>(name, [&]() -> Result {
    std::vector<Transform3d> poses;
    std::vector<double> values;
    for (const TextLine& line : SplitLines(content)) {
      const std::vector<TextToken> tokens = line.Tokens();
      if (tokens.empty()) continue;
      MAPSERVER_RETURN_IF_ERROR(ParseDoublesOfLine(name, line, tokens, 12, &values));
      Transform3d T = Transform3d::Identity();
      T.matrix().topRows<3>() = Matrix34FromRowMajor(values);
      poses.push_back(T);
    }
    return poses;
  });
}

StatusOr<std::vector<Transform3d>> ReadKittiOdometryPoses(const std::string& path) {
  StatusOr<std::string> content = ReadFileToString(path);
  if (!content.ok()) return content.status();
  return ParseKittiOdometryPoses(*content, path);
}

StatusOr<KittiOdometryCalib> ParseKittiOdometryCalib(std::string_view content,
                                                     const std::string& name) {
  using Result = StatusOr<KittiOdometryCalib>;
  return GuardExceptions<Result>(name, [&]() -> Result {
    StatusOr<KittiKeyValues> kv = ParseKittiKeyValues(content, name);
    if (!kv.ok()) return kv.status();
    KittiOdometryCalib calib;
    StatusOr<const KittiCalibEntry*> tr = kv->Find({"Tr"}, 12);
    if (!tr.ok()) return tr.status();
    calib.T_cam0_velo.matrix().topRows<3>() = Matrix34FromRowMajor((*tr)->values);
    static constexpr std::string_view kPKeys[4] = {"P0", "P1", "P2", "P3"};
    for (size_t i = 0; i < 4; ++i) {
      if (!kv->Has(kPKeys[i])) continue;
      StatusOr<const KittiCalibEntry*> p = kv->Find({kPKeys[i]}, 12);
      if (!p.ok()) return p.status();
      calib.P[i] = Matrix34FromRowMajor((*p)->values);
    }
    return calib;
  });
}

StatusOr<KittiOdometryCalib> ReadKittiOdometryCalib(const std::string& path) {
  StatusOr<std::string> content = ReadFileToString(path);
  if (!content.ok()) return content.status();
  return ParseKittiOdometryCalib(*content, path);
}

std::vector<Transform3d> LidarPosesFromCameraPoses(const std::vector<Transform3d>& T_cam0first_cam0,
                                                   const Transform3d& T_cam0_velo) {
  // Tr's rotation is rounded in the file; invert the full 4x4 rather than transposing.
  const Eigen::Matrix4d Tr = T_cam0_velo.matrix();
  const Eigen::Matrix4d Tr_inv = Tr.inverse();
  std::vector<Transform3d> T_velo0_velo;
  T_velo0_velo.reserve(T_cam0first_cam0.size());
  for (const Transform3d& P : T_cam0first_cam0) {
    Transform3d T;
    T.matrix() = Tr_inv * P.matrix() * Tr;
    T_velo0_velo.push_back(T);
  }
  return T_velo0_velo;
}

}  // namespace mapserver::readers

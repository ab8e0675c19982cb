#include "tests/eval/eval_scans.h"

namespace mapserver::eval {

void ApplySource(const DynamicsSource& source, std::vector<LabelledScan>& scans) {
  for (LabelledScan& s : scans) {
    s.probabilities = source.Estimate(s.points_sensor, s.truth, static_cast<uint64_t>(s.frame));
  }
}

LabelledScan KeepEveryNthRing(const LabelledScan& scan, int keep_every, const dynamics::RangeImageConfig& hdl64) {
  LabelledScan out = scan;
  out.points_sensor.clear();
  out.truth.clear();
  out.labelled.clear();
  out.object.clear();
  out.probabilities.clear();
  const dynamics::RangeImageProjector projector(hdl64);
  for (size_t i = 0; i < scan.points_sensor.size(); ++i) {
    const PointXYZI& p = scan.points_sensor[i];
    double range_m = 0;
    const int32_t pixel = projector.Pixel(p.x, p.y, p.z, &range_m);
    if (pixel < 0 || (pixel / hdl64.width) % keep_every != 0) continue;
    out.points_sensor.push_back(p);
    if (i < scan.truth.size()) out.truth.push_back(scan.truth[i]);
    if (i < scan.labelled.size()) out.labelled.push_back(scan.labelled[i]);
    if (i < scan.object.size()) out.object.push_back(scan.object[i]);
    if (i < scan.probabilities.size()) out.probabilities.push_back(scan.probabilities[i]);
  }
  return out;
}

}  // namespace mapserver::eval

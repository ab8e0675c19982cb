#include "tests/eval/eval_scans.h"

namespace mapserver::eval {

void ApplySource(const DynamicsSource& source, std::vector<LabelledScan>& scans) {
  for (LabelledScan& s : scans) {
    s.probabilities = source.Estimate(s.points_sensor, s.truth, static_cast<uint64_t>(s.frame));
  }
}

}  // namespace mapserver::eval

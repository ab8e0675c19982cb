#include "client/reconnect_backoff.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace mapserver::client {
namespace {

bool InRange(double value, double low, double high) {
  return std::isfinite(value) && value >= low && value <= high;
}

std::string Range(const char* low, const char* high, double got) {
  return std::string("expected a number in [") + low + ", " + high + "], got " + std::to_string(got);
}

}  // namespace

Status ValidateReconnectPolicy(const ReconnectPolicy& policy) {
  if (!InRange(policy.first_delay_s, 0.0, 3600.0)) {
    return InvalidArgumentError("reconnect_delay_s: " + Range("0", "3600", policy.first_delay_s));
  }
  if (!InRange(policy.max_delay_s, policy.first_delay_s, 3600.0)) {
    return InvalidArgumentError("reconnect_max_delay_s: " +
                                Range("reconnect_delay_s", "3600", policy.max_delay_s));
  }
  if (!InRange(policy.jitter, 0.0, 0.5)) {
    return InvalidArgumentError("reconnect_jitter: " + Range("0", "0.5", policy.jitter));
  }
  if (!InRange(policy.total_s, 0.0, 1e6)) {
    return InvalidArgumentError("reconnect_total_s: " + Range("0", "1e6", policy.total_s));
  }
  return Status::Ok();
}

ReconnectBackoff::ReconnectBackoff(const ReconnectPolicy& policy, uint64_t seed)
    : policy_(policy), rng_(seed), nominal_delay_s_(policy.first_delay_s) {}

std::optional<double> ReconnectBackoff::NextDelayS(double elapsed_s) {
  const double left_s = policy_.total_s - elapsed_s;
  // total_s == 0 means "never reconnect", even for an attempt at once.
  if (policy_.total_s <= 0.0 || left_s < 0.0 || budget_spent_) return std::nullopt;
  double delay_s = std::min(nominal_delay_s_, policy_.max_delay_s);
  if (policy_.jitter > 0.0) {
    std::uniform_real_distribution<double> factor(1.0 - policy_.jitter, 1.0 + policy_.jitter);
    delay_s *= factor(rng_);
  }
  nominal_delay_s_ = std::min(2.0 * nominal_delay_s_, policy_.max_delay_s);
  ++attempts_;
  // The last attempt comes at the end of the budget rather than not at all: a server that is
  // back just before then is still reached.
  if (delay_s >= left_s) {
    budget_spent_ = true;
    return left_s;
  }
  return delay_s;
}

}  // namespace mapserver::client

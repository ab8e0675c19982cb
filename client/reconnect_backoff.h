// When an IngestSession tries to reconnect after its stream broke: capped exponential backoff
// with jitter, bounded by a total time since the break (IngestOptions.reconnect_*). Kept apart
// from the session so that the schedule itself can be tested without a network.
// Thread-safety: one object per break, used by one thread.
#pragma once

#include <cstdint>
#include <optional>
#include <random>

#include "common/status.h"

namespace mapserver::client {

struct ReconnectPolicy {
  // Delay before the first attempt [s]; each further delay doubles it.
  double first_delay_s = 0.2;
  // No delay is longer than this [s] (before jitter).
  double max_delay_s = 10.0;
  // Each delay is scaled by a factor drawn uniformly from [1 - jitter, 1 + jitter], so that a
  // fleet that lost the same server does not come back in lockstep.
  double jitter = 0.1;
  // No attempt starts later than this after the break [s]; the last attempt is moved up to it.
  // 0: no attempt at all.
  double total_s = 300.0;
};

// INVALID_ARGUMENT naming the IngestOptions field (`reconnect_delay_s`, `reconnect_max_delay_s`,
// `reconnect_jitter`, `reconnect_total_s`) that is not finite or out of range.
Status ValidateReconnectPolicy(const ReconnectPolicy& policy);

class ReconnectBackoff {
 public:
  // `policy` must be valid (ValidateReconnectPolicy); `seed` makes the jitter reproducible.
  ReconnectBackoff(const ReconnectPolicy& policy, uint64_t seed);

  // How long to wait before the next attempt [s], given the time since the break
  // `elapsed_s`: the next capped, jittered delay, shortened so that the attempt starts no later
  // than total_s after the break. nullopt once total_s has passed (give up).
  std::optional<double> NextDelayS(double elapsed_s);

  // Attempts handed out so far.
  int attempts() const { return attempts_; }

 private:
  ReconnectPolicy policy_;
  std::mt19937_64 rng_;
  double nominal_delay_s_;
  int attempts_ = 0;
  bool budget_spent_ = false;  // the attempt at the end of total_s was handed out
};

}  // namespace mapserver::client

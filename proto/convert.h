// Conversions between mapserver.v1 messages and core types, shared by server and client, with
// the validation the API documents (errors name the field).
// Thread-safety: pure functions.
#pragma once

#include <string_view>

#include "mapserver/v1/common.pb.h"
#include "common/pose.h"
#include "common/status.h"

namespace mapserver::proto {

// A Transform message as T_a_b. INVALID_ARGUMENT naming `field` (e.g. "frame.t_odom_base") for a
// missing message when `required`, non-finite numbers, or a quaternion whose norm is not 1 within
// 1e-3 (the all-zero default included). The quaternion is normalised.
StatusOr<Transform3d> TransformFromProto(const v1::Transform& t, std::string_view field);
v1::Transform TransformToProto(const Transform3d& T);

}  // namespace mapserver::proto

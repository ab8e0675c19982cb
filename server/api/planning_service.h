// gRPC service mapserver.v1.PlanningService: routes on the map's road network (thesis ch. 3.4).
// A* on the OSM road graph with the straight-line heuristic; start and goal (map frame or
// latitude/longitude) are snapped to the closest point of a way the mode may use and joined to
// the route; vehicles respect oneway. The query function is transport-free so that the HTTP
// endpoint answers the same routes.
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/planning.grpc.pb.h"
#include "server/api/auth.h"
#include "server/map_runtime.h"
#include "server/service/route_queries.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// Raw: the service parses its requests (raw_calls.h).
using PlanningServiceBase = v1::PlanningService::WithRawCallbackMethod_PlanRoute<v1::PlanningService::Service>;

class PlanningServiceImpl final : public PlanningServiceBase {
 public:
  // `runtime` and `auth` (null: every call allowed) must outlive the service.
  explicit PlanningServiceImpl(MapRuntime* runtime, const Authenticator* auth = nullptr,
                               double max_snap_distance_m = service::kDefaultMaxSnapDistanceM)
      : runtime_(runtime), auth_(auth), max_snap_distance_m_(max_snap_distance_m) {}
  using PlanningServiceBase::PlanRoute;
  grpc::ServerUnaryReactor* PlanRoute(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                      grpc::ByteBuffer* response) override;

 private:
  MapRuntime* const runtime_;
  const Authenticator* const auth_;
  const double max_snap_distance_m_;
};

}  // namespace mapserver::api

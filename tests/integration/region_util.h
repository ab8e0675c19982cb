// Small helpers of the integration tests that read a map back through a node: an admin client
// and the cells of a box, with a test failure (not an exception) when the node does not answer.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <utility>

#include "client/map_client.h"
#include "tests/integration/server_process.h"

namespace mapserver::integration {

// An admin client of `server` (kTestAdminToken).
inline ::mapserver::client::MapClient AdminOf(const ServerProcess& server) {
  auto client = ::mapserver::client::MapClient::Connect(server.grpc_target(), WithToken(kTestAdminToken));
  EXPECT_TRUE(client.ok()) << client.status().ToString();
  return std::move(*client);
}

// Every cell of map `map_id` within `half_width_m` of the map origin in x and y and 5 m in z,
// as `client`'s node answers it; an empty region (and a test failure) on an error.
inline ::mapserver::client::Region CellsAround(const ::mapserver::client::MapClient& client, const std::string& map_id,
                                               double half_width_m) {
  ::mapserver::client::RegionQuery q;
  q.map_id = map_id;
  q.box_map = {-half_width_m, -half_width_m, -5, half_width_m, half_width_m, 5};
  auto region = client.GetRegion(q);
  EXPECT_TRUE(region.ok()) << map_id << ": " << region.status().ToString();
  return region.ok() ? std::move(*region) : ::mapserver::client::Region{};
}

}  // namespace mapserver::integration

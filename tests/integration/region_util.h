// Small helpers of the integration tests that read a map back through a node: an admin client
// and all the cells of a box, with a test failure (not an exception) when the node does not
// answer.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <string>
#include <tuple>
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
// as `client`'s node answers it, every page of the answer, sorted by cell centre (nodes may
// hold a map's blocks in another order); the first page's map version. An empty region (and
// a test failure) on an error.
inline ::mapserver::client::Region CellsAround(const ::mapserver::client::MapClient& client, const std::string& map_id,
                                               double half_width_m) {
  ::mapserver::client::RegionQuery q;
  q.map_id = map_id;
  q.box_map = {-half_width_m, -half_width_m, -5, half_width_m, half_width_m, 5};
  ::mapserver::client::Region all;
  for (int page = 0;; ++page) {
    auto region = client.GetRegion(q);
    EXPECT_TRUE(region.ok()) << map_id << ": " << region.status().ToString();
    if (!region.ok()) return ::mapserver::client::Region{};
    if (page == 0) {
      all.map_version = region->map_version;
      all.cell_size_m = region->cell_size_m;
    }
    all.cells.insert(all.cells.end(), region->cells.begin(), region->cells.end());
    if (!region->truncated) break;
    q.page_token = region->next_page_token;
  }
  std::sort(all.cells.begin(), all.cells.end(), [](const PackedCell& a, const PackedCell& b) {
    return std::tie(a.center_x_m, a.center_y_m, a.center_z_m) < std::tie(b.center_x_m, b.center_y_m, b.center_z_m);
  });
  return all;
}

}  // namespace mapserver::integration

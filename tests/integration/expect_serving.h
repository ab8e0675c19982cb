// The check integration tests run after feeding a server bad or hostile input: it still reports
// SERVING over gRPC health and answers an authorised region query.
#pragma once

#include <gtest/gtest.h>

#include <string>

#include "client/map_client.h"
#include "tests/integration/server_process.h"

namespace mapserver::integration {

inline void ExpectServing(const std::string& grpc_target, const std::string& token, const std::string& map_id) {
  auto client = ::mapserver::client::MapClient::Connect(grpc_target, WithToken(token));
  ASSERT_TRUE(client.ok()) << client.status().ToString();
  auto health = client->Health();
  ASSERT_TRUE(health.ok()) << health.status().ToString();
  EXPECT_EQ(*health, ::mapserver::client::HealthState::kServing);
  ::mapserver::client::RegionQuery q;
  q.map_id = map_id;
  q.box_map = {-10, -10, -10, 10, 10, 10};
  auto region = client->GetRegion(q);
  EXPECT_TRUE(region.ok()) << region.status().ToString();
}

}  // namespace mapserver::integration

// Internal to client/: the state behind a MapClient, shared by map_client.cc and
// ingest_session.cc. Not part of the public API.
// Thread-safety: immutable after Connect; gRPC channels and stubs are thread-safe.
#pragma once

#include <grpcpp/channel.h>
#include <grpcpp/client_context.h>

#include <chrono>
#include <memory>
#include <string>

#include "client/map_client.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "mapserver/v1/admin.grpc.pb.h"
#include "mapserver/v1/ingest.grpc.pb.h"
#include "mapserver/v1/localization.grpc.pb.h"
#include "mapserver/v1/map.grpc.pb.h"

namespace mapserver::client {

struct MapClient::Impl {
  std::string target;
  ClientOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<grpc::health::v1::Health::Stub> health;
  std::unique_ptr<v1::AdminService::Stub> admin;
  std::unique_ptr<v1::MapService::Stub> map;
  std::unique_ptr<v1::LocalizationService::Stub> localization;
  std::unique_ptr<v1::IngestService::Stub> ingest;

  // The token of the options, for every call.
  void AddToken(grpc::ClientContext* context) const {
    if (!options.token.empty()) context->AddMetadata("authorization", "Bearer " + options.token);
  }
  // The token and a deadline timeout_s from now.
  void Prepare(grpc::ClientContext* context) const {
    context->set_deadline(std::chrono::system_clock::now() +
                          std::chrono::duration_cast<std::chrono::system_clock::duration>(
                              std::chrono::duration<double>(options.timeout_s)));
    AddToken(context);
  }
};

// The client-side Pose of a server estimate (a zero quaternion becomes the identity rotation).
Pose PoseFromProto(const v1::PoseEstimate& estimate);

}  // namespace mapserver::client

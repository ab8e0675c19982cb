# The public API: generated protobuf and gRPC C++ code. Generated code keeps its own flags (no
# mapserver_warnings) and its headers are SYSTEM for everyone who includes them.

set(MAPSERVER_PROTO_OUT "${CMAKE_CURRENT_BINARY_DIR}")

# Generates C++ messages and gRPC stubs for PROTOS into `target`.
function(mapserver_proto_target target)
  cmake_parse_arguments(ARG "" "" "PROTOS" ${ARGN})
  add_library(${target} STATIC)
  protobuf_generate(TARGET ${target} LANGUAGE cpp PROTOS ${ARG_PROTOS}
    IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR} PROTOC_OUT_DIR ${MAPSERVER_PROTO_OUT})
  protobuf_generate(TARGET ${target} LANGUAGE grpc PROTOS ${ARG_PROTOS}
    GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
    PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
    IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR} PROTOC_OUT_DIR ${MAPSERVER_PROTO_OUT})
  target_include_directories(${target} SYSTEM PUBLIC ${MAPSERVER_PROTO_OUT})
  target_link_libraries(${target} PUBLIC protobuf::libprotobuf gRPC::grpc++)
endfunction()

# mapserver.v1: everything the server implements and the client calls.
mapserver_proto_target(mapserver_proto PROTOS
  mapserver/v1/common.proto
  mapserver/v1/ingest.proto
  mapserver/v1/map.proto
  mapserver/v1/localization.proto
  mapserver/v1/planning.proto
  mapserver/v1/admin.proto
)

# grpc.health.v1 for clients only: the server uses gRPC's built-in health service, and linking
# this into it would register the same descriptor twice.
mapserver_proto_target(mapserver_health_proto PROTOS grpc/health/v1/health.proto)

# Message <-> core type conversions with the API's validation, shared by server and client.
mapserver_library(mapserver_proto_convert SOURCES convert.cc)
target_link_libraries(mapserver_proto_convert PUBLIC mapserver_proto mapserver_common Eigen3::Eigen)

#!/usr/bin/env bash
# Starts mapserver on the embedded store (./var), creates the demo map, registers a robot and
# replays real KITTI scans into it, then leaves the server running (Ctrl-C stops it).
#
#   deploy/run-demo.sh [KITTI_DIR]
#
# KITTI_DIR: a KITTI tracking folder (pcd/ + oxts*/ + calib/), a KITTI odometry folder
# (velodyne/ + poses.txt + calib.txt) or a folder of PCD files. Default: the shared data's
# kitti-tracking-0000 when it exists. Files are read in place.
set -euo pipefail

here="$(cd "$(dirname "$0")/.." && pwd)"
bin="$here/build/bin"
data_dir="${MAPSERVER_DEMO_DATA_DIR:-$here/var}"
source_dir="${1:-${MAPSERVER_DATA_DIR:-$here/../shared/data}/kitti-tracking-0000}"
grpc_port="${MAPSERVER_GRPC_PORT:-50051}"
http_port="${MAPSERVER_HTTP_PORT:-8080}"

if [ ! -x "$bin/mapserver" ] || [ ! -x "$bin/mapctl" ]; then
  echo "run-demo: build first (cmake --preset release && cmake --build --preset release)" >&2
  exit 2
fi
if [ ! -d "$source_dir" ]; then
  echo "run-demo: no scans at $source_dir; name a KITTI tracking, odometry or PCD folder" >&2
  exit 2
fi

"$bin/mapserver" --data-dir "$data_dir" --grpc-port "$grpc_port" --http-port "$http_port" &
server_pid=$!
trap 'kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true' EXIT INT TERM

server="127.0.0.1:$grpc_port"
for _ in $(seq 1 600); do
  if "$bin/mapctl" health --server "$server" >/dev/null 2>&1; then break; fi
  if ! kill -0 "$server_pid" 2>/dev/null; then echo "run-demo: mapserver exited" >&2; exit 1; fi
  sleep 0.1
done

if ! "$bin/mapctl" maps list --server "$server" | grep -q '"map_id": "demo"'; then
  "$bin/mapctl" maps create demo --server "$server" >/dev/null
fi
"$bin/mapctl" robots register demo-robot --map demo --server "$server" >/dev/null
echo "run-demo: replaying $source_dir into map 'demo' (resumes where an earlier run stopped)"
"$bin/mapctl" replay "$source_dir" --robot demo-robot --map demo --resume --server "$server"
echo "run-demo: map 'demo' is served at grpc=$server http=127.0.0.1:$http_port; Ctrl-C stops the server"
wait "$server_pid"

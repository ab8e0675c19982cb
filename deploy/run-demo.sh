#!/usr/bin/env bash
# Starts mapserver on the embedded store (./var), creates the demo map, registers a robot and
# replays real KITTI scans into it, then leaves the server running (Ctrl-C stops it) with the
# map browsable in the web viewer.
#
#   deploy/run-demo.sh [KITTI_DIR]
#
# KITTI_DIR: a KITTI tracking folder (pcd/ + oxts*/ + calib/), a KITTI odometry folder
# (velodyne/ + poses.txt + calib.txt) or a folder of PCD files. Default: the shared data's
# kitti-tracking-0000 when it exists, else the SYNTHETIC street scene of `mapeval
# synthetic-scene` (written to <data dir>/synthetic-street and labelled synthetic). Real files
# are read in place.
#
# Tokens: the server writes its admin and read-only viewer tokens to <data dir>/admin.token and
# <data dir>/viewer.token at the first start; the robot streams with the token its registration
# returned. The viewer asks for the viewer token once per browser session.
set -euo pipefail

here="$(cd "$(dirname "$0")/.." && pwd)"
bin="$here/build/bin"
data_dir="${MAPSERVER_DEMO_DATA_DIR:-$here/var}"
source_dir="${1:-}"
default_real="${MAPSERVER_DATA_DIR:-$here/../shared/data}/kitti-tracking-0000"
grpc_port="${MAPSERVER_GRPC_PORT:-50051}"
http_port="${MAPSERVER_HTTP_PORT:-8080}"

if [ ! -x "$bin/mapserver" ] || [ ! -x "$bin/mapctl" ]; then
  echo "run-demo: build first (cmake --preset release && cmake --build --preset release)" >&2
  exit 2
fi
synthetic=0
if [ -z "$source_dir" ]; then
  if [ -d "$default_real" ]; then
    source_dir="$default_real"
  else
    source_dir="$data_dir/synthetic-street"
    synthetic=1
  fi
fi
if [ "$synthetic" = 1 ]; then
  if [ ! -f "$source_dir/poses.txt" ]; then
    echo "run-demo: no real KITTI data at $default_real; writing the SYNTHETIC street scene to $source_dir"
    mkdir -p "$data_dir"
    "$bin/mapeval" synthetic-scene --out "$source_dir"
  fi
elif [ ! -d "$source_dir" ]; then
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

admin=(--server "$server" --token-file "$data_dir/admin.token")
if ! "$bin/mapctl" maps list "${admin[@]}" | grep -q '"map_id": "demo"'; then
  "$bin/mapctl" maps create demo "${admin[@]}" >/dev/null
fi
robot_token="$("$bin/mapctl" robots register demo-robot --map demo "${admin[@]}")"
label="$source_dir"
if [ "$synthetic" = 1 ]; then label="$source_dir (SYNTHETIC)"; fi
echo "run-demo: replaying $label into map 'demo' (resumes where an earlier run stopped)"
MAPSERVER_TOKEN="$robot_token" "$bin/mapctl" replay "$source_dir" --robot demo-robot --map demo --resume \
  --server "$server"
echo "run-demo: map 'demo' is served at grpc=$server http=127.0.0.1:$http_port"
echo "run-demo: web viewer: http://127.0.0.1:$http_port/  (read-only token: $(cat "$data_dir/viewer.token"))"
echo "run-demo: Ctrl-C stops the server"
wait "$server_pid"

#!/usr/bin/env bash
# Starts a cluster on this machine's loopback: 3 nats-server processes forming one JetStream
# cluster, and N mapserver nodes sharing it (storage.engine jetstream, 3 replicas). Prints every
# port and data folder, then waits; Ctrl-C (or SIGTERM) stops everything.
#
#   deploy/cluster/run-local.sh [--nodes N] [--dir DIR] [--base-port P] [--check]
#
#   --nodes N      mapserver nodes (default 3)
#   --dir DIR      where the configurations, data folders and logs go (default ./var/cluster);
#                  kept across runs, so the cluster restarts with its maps
#   --base-port P  NATS clients on P..P+2, NATS routes on P+100..P+102, mapserver gRPC on
#                  P+200.., HTTP on P+300.. (default 14222)
#   --check        start, wait until every node's /readyz answers 200, print, stop (exit 0), or
#                  exit 1 naming what did not come up
#
# Needs nats-server (deploy/install-deps.sh installs it) and a built mapserver (build/bin, or
# MAPSERVER_BIN). The tokens: <dir>/node-<i>/admin.token on every node is the same one
# (auth.admin_token in the generated configurations); robots registered on any node stream to any.
set -euo pipefail

here="$(cd "$(dirname "$0")/../.." && pwd)"
nodes=3
dir="$here/var/cluster"
base_port=14222
check=0
while [ $# -gt 0 ]; do
  case "$1" in
    --nodes) nodes="$2"; shift 2 ;;
    --dir) dir="$2"; shift 2 ;;
    --base-port) base_port="$2"; shift 2 ;;
    --check) check=1; shift ;;
    -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
    *) echo "run-local: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
case "$nodes" in ''|*[!0-9]*) echo "run-local: --nodes wants a number, got '$nodes'" >&2; exit 2 ;; esac
if [ "$nodes" -lt 1 ]; then echo "run-local: --nodes must be at least 1" >&2; exit 2; fi
mapserver="${MAPSERVER_BIN:-$here/build/bin/mapserver}"
nats_server="$(command -v nats-server || true)"
if [ -z "$nats_server" ]; then echo "run-local: nats-server not found (bash deploy/install-deps.sh)" >&2; exit 2; fi
if [ ! -x "$mapserver" ]; then
  echo "run-local: $mapserver not built (cmake --preset release && cmake --build --preset release)" >&2
  exit 2
fi
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"

pids=()
stop_all() {
  for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
}
trap stop_all EXIT
trap 'exit 130' INT TERM

# The admin token every node accepts (kept in the folder, made once).
token_file="$dir/admin.token"
if [ ! -s "$token_file" ]; then
  (umask 077; head -c 24 /dev/urandom | od -An -tx1 | tr -d ' \n' | sed 's/^/adm-/' > "$token_file")
fi
admin_token="$(cat "$token_file")"

routes=""
for i in 1 2 3; do
  routes="${routes:+$routes,}nats://127.0.0.1:$((base_port + 99 + i))"
done
urls=""
for i in 1 2 3; do
  mkdir -p "$dir/nats-$i"
  cat > "$dir/nats-$i/nats.conf" <<CONF
server_name: n$i
listen: 127.0.0.1:$((base_port + i - 1))
jetstream { store_dir: "$dir/nats-$i/store" }
cluster {
  name: mapserver-local
  listen: 127.0.0.1:$((base_port + 99 + i))
  routes: [$(echo "$routes" | sed 's/,/, /g')]
}
CONF
  "$nats_server" -c "$dir/nats-$i/nats.conf" > "$dir/nats-$i/nats.log" 2>&1 &
  pids+=($!)
  urls="${urls:+$urls,}nats://127.0.0.1:$((base_port + i - 1))"
done

for i in $(seq 1 "$nodes"); do
  node_dir="$dir/node-$i"
  mkdir -p "$node_dir"
  cat > "$node_dir/mapserver.json" <<CONF
{
  "data_dir": "$node_dir",
  "grpc": {"listen_address": "127.0.0.1", "port": $((base_port + 199 + i))},
  "http": {"listen_address": "127.0.0.1", "port": $((base_port + 299 + i))},
  "auth": {"admin_token": "$admin_token"},
  "storage": {"engine": "jetstream", "jetstream_url": "$urls", "jetstream_replicas": 3,
              "node_id": "node-$i"}
}
CONF
done

ready() { curl -fsS -o /dev/null "http://127.0.0.1:$1/readyz" 2>/dev/null; }
# One node after the other: the first creates the replicated streams and buckets (which takes a
# few seconds while the servers elect their leaders); the others find them.
for i in $(seq 1 "$nodes"); do
  port=$((base_port + 299 + i))
  deadline=$((SECONDS + 90))
  attempt=1
  "$mapserver" --config "$dir/node-$i/mapserver.json" >> "$dir/node-$i/mapserver.log" 2>&1 &
  pid=$!
  pids+=("$pid")
  until ready "$port"; do
    if ! kill -0 "$pid" 2>/dev/null; then
      # A start before the JetStream cluster has its leaders fails (UNAVAILABLE); a supervisor
      # would start it again, and so does this script, until the deadline.
      if [ "$SECONDS" -ge "$deadline" ]; then break; fi
      attempt=$((attempt + 1))
      sleep 1
      "$mapserver" --config "$dir/node-$i/mapserver.json" >> "$dir/node-$i/mapserver.log" 2>&1 &
      pid=$!
      pids+=("$pid")
      continue
    fi
    if [ "$SECONDS" -ge "$deadline" ]; then break; fi
    sleep 0.3
  done
  if ! ready "$port"; then
    echo "run-local: node $i (http $port) not ready within 90 s ($attempt starts); its log:" >&2
    tail -20 "$dir/node-$i/mapserver.log" >&2
    exit 1
  fi
done

echo "JetStream cluster: $urls (configurations and logs in $dir/nats-{1,2,3})"
printf '%-8s %-17s %-22s %s\n' node grpc http "data folder"
for i in $(seq 1 "$nodes"); do
  printf '%-8s 127.0.0.1:%-7s http://127.0.0.1:%-6s %s\n' "node-$i" "$((base_port + 199 + i))" \
    "$((base_port + 299 + i))" "$dir/node-$i"
done
echo "admin token: $token_file"
if [ "$check" = 1 ]; then
  echo "run-local: all $nodes nodes ready"
  exit 0
fi
echo "Ctrl-C stops the cluster."
wait

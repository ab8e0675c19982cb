#!/usr/bin/env bash
# Checks deploy/cluster/systemd's units with `systemd-analyze verify` (no systemd needs to run):
# copies them to a temporary folder with ExecStart pointing at the given binaries, and fails on
# any complaint (systemd-analyze exits 0 on most of them, so its output must be empty).
#
#   deploy/cluster/verify-units.sh MAPSERVER_BINARY [NATS_SERVER_BINARY]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
mapserver="${1:?usage: verify-units.sh MAPSERVER_BINARY [NATS_SERVER_BINARY]}"
nats_server="${2:-$(command -v nats-server)}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for unit in "$here"/systemd/*.service; do
  sed -e "s|/usr/local/bin/mapserver|$mapserver|g" -e "s|/usr/sbin/nats-server|$nats_server|g" "$unit" \
    > "$tmp/$(basename "$unit")"
done
status=0
for unit in "$tmp"/*@.service; do
  instance="${unit%@.service}@1.service"
  cp "$unit" "$instance"
  out="$(cd "$tmp" && systemd-analyze verify "./$(basename "$instance")" 2>&1)" || status=$?
  if [ -n "$out" ] || [ "$status" != 0 ]; then
    echo "verify-units: $(basename "$unit"): systemd-analyze verify says (exit $status):" >&2
    echo "$out" >&2
    exit 1
  fi
  echo "verify-units: $(basename "$unit") ok"
done

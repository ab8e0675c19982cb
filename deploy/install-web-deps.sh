#!/usr/bin/env bash
# Installs the web viewer's npm packages exactly as web/package-lock.json locks them (`npm ci`,
# from the configured npm registry or its mirror), unless web/node_modules already matches the
# lock. Called by deploy/install-deps.sh; safe to run again. The C++/web build itself never
# downloads anything: it only checks that this has been run.
set -euo pipefail

web="$(cd "$(dirname "${BASH_SOURCE[0]}")/../web" && pwd)"
if ! command -v npm >/dev/null 2>&1; then
  echo "install-web-deps: npm not found (Debian: install nodejs, which ships npm)" >&2
  exit 1
fi
lock="$web/package-lock.json"
stamp="$web/node_modules/.mapserver-lock.sha256"
want="$(sha256sum "$lock" | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$web/node_modules/.bin/vite" ]; then
  echo "install-web-deps: web/node_modules matches web/package-lock.json"
  exit 0
fi
echo "install-web-deps: npm ci in web/"
(cd "$web" && npm ci --no-audit --no-fund)
echo "$want" > "$stamp"

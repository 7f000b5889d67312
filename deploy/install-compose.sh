#!/bin/bash
# Install the Docker Compose v2 CLI plugin (`docker compose`) on a host without internet access
# to GitHub or a container registry. Debian bookworm packages only Compose v1 (`docker-compose`
# 1.29, a different code base); the Compose v2 binary reaches us from PyPI, where the sdist
# `compose-go` ships the upstream static x86_64 build (v2.40.3). We never `pip install` it (its
# wrapper drops the exit status and its build script clones from GitHub): we download the pinned
# sdist, check both hashes, and place the binary where the docker CLI looks for plugins.
# Idempotent: does nothing when `docker compose version` already works. Needs root.
set -euo pipefail
VERSION=2.40.3
SDIST_SHA256=d42aa5ffe26ff876347b62172da739064454ad59ad5dd44de933ec9594e8c1d8
BINARY_SHA256=dba9d98e1ba5bfe11d88c99b9bd32fc4a0624a30fafe68eea34d61a3e42fd372
PLUGIN_DIR=${PLUGIN_DIR:-/usr/local/lib/docker/cli-plugins}
PIP=${PIP:-python3 -m pip}
DOCKER=${DOCKER:-docker}
log() { printf '[compose] %s\n' "$*" >&2; }

if "$DOCKER" compose version >/dev/null 2>&1; then
  log "already installed: $("$DOCKER" compose version)"
  exit 0
fi
[ "$(uname -m)" = x86_64 ] || { log "only x86_64 is packaged this way; install Compose v2 by hand"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
$PIP download --quiet --no-deps --no-binary :all: --disable-pip-version-check \
  -d "$tmp" "compose-go==$VERSION" >"$tmp/pip.log" 2>&1 || { tail -n 20 "$tmp/pip.log" >&2; exit 1; }
sdist="$tmp/compose_go-$VERSION.tar.gz"
echo "$SDIST_SHA256  $sdist" | sha256sum --check --quiet - \
  || { log "sha256 of $sdist does not match the pinned $SDIST_SHA256"; exit 1; }
tar -xzf "$sdist" -C "$tmp" "compose_go-$VERSION/src/compose/docker-compose"
binary="$tmp/compose_go-$VERSION/src/compose/docker-compose"
echo "$BINARY_SHA256  $binary" | sha256sum --check --quiet - \
  || { log "sha256 of the packaged binary does not match the pinned $BINARY_SHA256"; exit 1; }
install -D -m 0755 "$binary" "$PLUGIN_DIR/docker-compose"
log "installed $("$DOCKER" compose version) as $PLUGIN_DIR/docker-compose"

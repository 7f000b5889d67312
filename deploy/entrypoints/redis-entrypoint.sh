#!/bin/sh
# Redis entrypoint of the lbd-eval stack (offline image and registry wrapper of redis:7-bookworm):
# requires REDIS_PASSWORD (no default), writes it to a config file on the container's /tmp (not
# the command line, where `ps` on the host would show it), persists to /data with an append-only
# file, and runs redis-server as the redis user. Extra arguments go to redis-server.
set -eu
if [ -z "${REDIS_PASSWORD:-}" ]; then
  echo "redis-entrypoint: REDIS_PASSWORD is not set (see docs/operations.md)" >&2
  exit 1
fi
case "$REDIS_PASSWORD" in
  *[!A-Za-z0-9._~-]*)
    echo "redis-entrypoint: REDIS_PASSWORD may contain only A-Z a-z 0-9 . _ ~ -" \
      "(it is embedded in redis:// URLs); e.g. openssl rand -hex 32" >&2
    exit 1 ;;
esac
umask 077
conf=$(mktemp)
cat > "$conf" <<CONF
bind * -::*
port 6379
protected-mode yes
requirepass $REDIS_PASSWORD
dir /data
appendonly yes
appendfsync everysec
CONF
unset REDIS_PASSWORD
exec redis-server "$conf" "$@"

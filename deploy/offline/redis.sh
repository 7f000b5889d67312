#!/bin/bash
# Redis 7 image from Debian bookworm's packages (no registry): redis-server and redis-cli, our
# entrypoint and healthcheck (deploy/entrypoints/), user redis (uid 999, as in the official image).
# Environment: IMG, RECIPE_HASH (see common.sh).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
# shellcheck source=common.sh
. "$HERE/common.sh"
ENTRY=$(realpath "$HERE/../entrypoints")
INCLUDE=redis-server,dash,coreutils,libc-bin
HOOKS=(
  --extract-hook='echo "redis:x:999:999:Redis:/data:/usr/sbin/nologin" >> "$1/etc/passwd"; echo "redis:x:999:" >> "$1/etc/group"'
  --extract-hook="install -D -m 0755 '$ENTRY/redis-entrypoint.sh' \"\$1/usr/local/bin/lbd-redis-entrypoint\" && install -D -m 0755 '$ENTRY/redis-healthcheck.sh' \"\$1/usr/local/bin/lbd-healthcheck\""
  --extract-hook='rm -f "$1/etc/redis/redis.conf"; mkdir -p "$1/data" "$1/tmp" && chmod 1777 "$1/tmp" && chown 999:999 "$1/data" && chmod 0750 "$1/data"'
  --extract-hook='chroot "$1" /usr/bin/redis-server --version'
)
CHANGES=(
  -c 'ENV LANG=C.UTF-8'
  -c 'USER 999:999'
  -c 'WORKDIR /data'
  -c 'EXPOSE 6379'
  -c 'VOLUME /data'
  -c 'ENTRYPOINT ["/usr/local/bin/lbd-redis-entrypoint"]'
  -c 'CMD []'
)
build_image
"$DOCKER" run --rm --network none --entrypoint redis-server "$IMG" --version

#!/bin/bash
# PostgreSQL 15 image from Debian bookworm's packages (no registry): the server binaries, our
# entrypoint and healthcheck (deploy/entrypoints/), user postgres (uid 999, as in the official
# image, so either image can own the same volume). The LLVM JIT and perl (200 MB) are dropped:
# the entrypoint sets jit = off and nothing here runs perl. (docker import cannot set STOPSIGNAL:
# docker-compose.yml stops it with SIGINT, a fast shutdown.)
# Environment: IMG, RECIPE_HASH (see common.sh).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
# shellcheck source=common.sh
. "$HERE/common.sh"
ENTRY=$(realpath "$HERE/../entrypoints")
INCLUDE=postgresql-15,dash,coreutils,libc-bin
HOOKS=(
  --extract-hook='echo "postgres:x:999:999:PostgreSQL:/var/lib/postgresql:/usr/sbin/nologin" >> "$1/etc/passwd"; echo "postgres:x:999:" >> "$1/etc/group"'
  --extract-hook='rm -rf "$1"/usr/lib/postgresql/15/lib/llvmjit* "$1"/usr/lib/postgresql/15/lib/bitcode "$1"/usr/lib/x86_64-linux-gnu/libLLVM-* "$1"/usr/lib/x86_64-linux-gnu/libz3.so* "$1"/usr/lib/x86_64-linux-gnu/perl "$1"/usr/share/perl "$1"/usr/lib/x86_64-linux-gnu/perl-base'
  --extract-hook="install -D -m 0755 '$ENTRY/postgres-entrypoint.sh' \"\$1/usr/local/bin/lbd-postgres-entrypoint\" && install -D -m 0755 '$ENTRY/postgres-healthcheck.sh' \"\$1/usr/local/bin/lbd-healthcheck\""
  --extract-hook='[ -e "$1/var/run" ] || ln -s /run "$1/var/run"; mkdir -p "$1/run/postgresql" "$1/var/lib/postgresql/data" "$1/tmp" && chmod 1777 "$1/tmp" && chown -R 999:999 "$1/run/postgresql" "$1/var/lib/postgresql" && chmod 0700 "$1/var/lib/postgresql/data" && chmod 2775 "$1/run/postgresql"'
  --extract-hook='chroot "$1" /usr/lib/postgresql/15/bin/postgres --version'
)
CHANGES=(
  -c 'ENV LANG=C.UTF-8 PGDATA=/var/lib/postgresql/data PATH=/usr/lib/postgresql/15/bin:/usr/local/bin:/usr/bin:/bin'
  -c 'USER 999:999'
  -c 'EXPOSE 5432'
  -c 'VOLUME /var/lib/postgresql/data'
  -c 'ENTRYPOINT ["/usr/local/bin/lbd-postgres-entrypoint"]'
  -c 'CMD []'
)
build_image
"$DOCKER" run --rm --network none --entrypoint postgres "$IMG" --version

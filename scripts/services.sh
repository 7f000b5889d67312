#!/usr/bin/env bash
# Install and start what the full test suite talks to, on a Debian 12 machine (run as root):
# Docker engine (+ mmdebstrap, for the runner image), PostgreSQL, Redis, Chromium, bubblewrap,
# stress-ng (the ROBO load benchmark).
# Idempotent: installs only what is missing, starts only what is not running.
# Writes .lbd-services.env with the URLs the tests read. LBD_SERVICES=none skips all of it.
set -euo pipefail
cd "$(dirname "$0")/.."
[ "${LBD_SERVICES:-all}" = none ] && exit 0
log() { printf '[services] %s\n' "$*" >&2; }
if [ "$(id -u)" != 0 ]; then
  log "not root: not installing or starting services (tests that need them are skipped)"
  exit 0
fi

pkgs=()
command -v dockerd >/dev/null || pkgs+=(docker.io)
command -v mmdebstrap >/dev/null || pkgs+=(mmdebstrap)
ls /usr/lib/postgresql/*/bin/postgres >/dev/null 2>&1 || pkgs+=(postgresql)
command -v redis-server >/dev/null || pkgs+=(redis-server)
command -v chromium >/dev/null || pkgs+=(chromium fonts-dejavu-core)
command -v bwrap >/dev/null || pkgs+=(bubblewrap)
command -v stress-ng >/dev/null || pkgs+=(stress-ng)  # bench/robo_load.py
if [ ${#pkgs[@]} -gt 0 ]; then
  log "installing ${pkgs[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null
  apt-get install -y -qq --no-install-recommends "${pkgs[@]}" >/var/log/lbd-apt.log 2>&1 \
    || { tail -n 30 /var/log/lbd-apt.log >&2; exit 1; }
fi

# Docker engine (no systemd here: start dockerd by hand, once).
if ! docker info >/dev/null 2>&1; then
  log "starting dockerd"
  setsid nohup dockerd >/var/log/dockerd.log 2>&1 < /dev/null &
  for _ in $(seq 1 60); do docker info >/dev/null 2>&1 && break; sleep 0.5; done
  docker info >/dev/null 2>&1 || { tail -n 20 /var/log/dockerd.log >&2; exit 1; }
fi
# Docker Compose v2 for the deployment tests (tests/deploy): Debian has only v1; pinned, from PyPI.
deploy/install-compose.sh || log "docker compose (v2) could not be installed: tests/deploy will fail"

# PostgreSQL: Debian's cluster, a role and a database for the tests.
pgver=$(ls /usr/lib/postgresql | sort -n | tail -n 1)
pg_lsclusters -h 2>/dev/null | grep -q . || pg_createcluster "$pgver" main >/dev/null
cluster=$(pg_lsclusters -h | head -n 1 | awk '{print $1" "$2}')
if ! pg_lsclusters -h | head -n 1 | grep -q online; then
  log "starting PostgreSQL $cluster"
  # shellcheck disable=SC2086
  pg_ctlcluster $cluster start
fi
pgport=$(pg_lsclusters -h | head -n 1 | awk '{print $3}')
psql_su() { runuser -u postgres -- psql -p "$pgport" -v ON_ERROR_STOP=1 -qAt "$@"; }
psql_su -c "SELECT 1 FROM pg_roles WHERE rolname='lbd'" | grep -q 1 \
  || psql_su -c "CREATE ROLE lbd LOGIN PASSWORD 'lbd' CREATEDB"
psql_su -c "SELECT 1 FROM pg_database WHERE datname='lbd_test'" | grep -q 1 \
  || psql_su -c "CREATE DATABASE lbd_test OWNER lbd"

# Redis: a throwaway instance without persistence.
if ! redis-cli -p 6379 ping >/dev/null 2>&1; then
  log "starting redis-server"
  redis-server --daemonize yes --port 6379 --bind 127.0.0.1 --save '' --appendonly no \
    --logfile /var/log/lbd-redis.log
  for _ in $(seq 1 40); do redis-cli -p 6379 ping >/dev/null 2>&1 && break; sleep 0.25; done
fi

cat > .lbd-services.env <<ENV
export LBD_TEST_POSTGRES_URL=postgresql+psycopg://lbd:lbd@127.0.0.1:${pgport}/lbd_test
export LBD_TEST_REDIS_URL=redis://127.0.0.1:6379/0
export LBD_TEST_CHROMIUM=$(command -v chromium)
ENV
log "ready: docker, postgresql:${pgport}, redis:6379, chromium"

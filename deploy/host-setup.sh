#!/bin/bash
# Prepare a host to run the lbd-eval compose stack's workers (once per boot, as root; idempotent).
#
# The worker starts controller containers through the host's Docker engine, and the engine
# bind-mounts host paths into them. So the directories the worker works in must exist on the
# host, at the same paths inside the worker:
#   /run/lbd-sandbox (the sandbox's fixed root): each controller's working directory is a small
#     tmpfs (nosymfollow,nosuid,nodev,noexec) the worker mounts here. For the engine to see a mount
#     made inside the worker container, this directory must be a *shared* mount on the host: we
#     bind it onto itself (keeping whatever is mounted in it) and mark it rshared. (systemd
#     hosts mount / and /run shared already; hosts without systemd, like our CI, do not.)
#   LBD_WORKER_TMP (default /var/lib/lbd-eval/worker-tmp): where the worker unpacks submissions
#     (TMPDIR); they are mounted read-only into the controllers.
# Mounts vanish at reboot: run this from boot (a systemd unit, rc.local; docs/operations.md).
set -euo pipefail
SANDBOX_DIR=/run/lbd-sandbox
WORKER_TMP=${LBD_WORKER_TMP:-/var/lib/lbd-eval/worker-tmp}
log() { printf '[host-setup] %s\n' "$*" >&2; }
[ "$(id -u)" = 0 ] || { log "run as root"; exit 1; }

mkdir -p "$SANDBOX_DIR" "$WORKER_TMP"
chmod 0711 "$WORKER_TMP"
chmod 0711 "$SANDBOX_DIR"
if ! mountpoint -q "$SANDBOX_DIR"; then
  mount --rbind "$SANDBOX_DIR" "$SANDBOX_DIR"
  log "bound $SANDBOX_DIR onto itself"
fi
mount --make-rshared "$SANDBOX_DIR"
propagation=$(findmnt -n -o PROPAGATION --target "$SANDBOX_DIR")
case "$propagation" in
  shared*) ;;
  *) log "$SANDBOX_DIR has propagation '$propagation', expected shared"; exit 1 ;;
esac
docker info >/dev/null 2>&1 || log "warning: no Docker engine answers (start dockerd)"
docker compose version >/dev/null 2>&1 || log "warning: no 'docker compose' (deploy/install-compose.sh)"
log "ready: $SANDBOX_DIR ($propagation), $WORKER_TMP"

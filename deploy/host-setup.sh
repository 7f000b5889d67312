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
#   /run/lbd-cores: one lock file per reserved core, shared by every worker and every
#     `lbd score robo` of the host, so that two evaluations never run timed episodes on one core
#     (sandbox/cores.py). World-writable (sticky): anyone's episodes take cores from it.
#   the controllers' cgroup parent lbd-timed (sandbox/runners/cgroups.py, whose values these
#     are): a CPU weight above ordinary processes, and memory and pids limits for all controllers
#     of the host together. The workers see /sys/fs/cgroup read-only, so the host sets it.
# Mounts vanish at reboot: run this from boot (a systemd unit, rc.local; docs/operations.md).
set -euo pipefail
CORES_DIR=/run/lbd-cores
CGROUP_PARENT=lbd-timed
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
mkdir -p "$CORES_DIR"
chmod 1777 "$CORES_DIR"
mem_half=$(awk '/^MemTotal:/ { printf "%d", $2 * 1024 / 2 }' /proc/meminfo)
if [ -f /sys/fs/cgroup/cgroup.controllers ]; then  # cgroup v2
  mkdir -p "/sys/fs/cgroup/$CGROUP_PARENT"
  echo "+cpu +memory +pids" > /sys/fs/cgroup/cgroup.subtree_control 2>/dev/null || true
  echo 800 > "/sys/fs/cgroup/$CGROUP_PARENT/cpu.weight" || log "warning: cannot set cpu.weight"
  echo 8192 > "/sys/fs/cgroup/$CGROUP_PARENT/pids.max" || true
  echo "$mem_half" > "/sys/fs/cgroup/$CGROUP_PARENT/memory.max" || true
else  # cgroup v1
  for controller in cpu memory pids; do mkdir -p "/sys/fs/cgroup/$controller/$CGROUP_PARENT"; done
  echo 8192 > "/sys/fs/cgroup/cpu/$CGROUP_PARENT/cpu.shares" || log "warning: cannot set cpu.shares"
  echo 8192 > "/sys/fs/cgroup/pids/$CGROUP_PARENT/pids.max" || true
  echo "$mem_half" > "/sys/fs/cgroup/memory/$CGROUP_PARENT/memory.limit_in_bytes" || true
fi
docker info >/dev/null 2>&1 || log "warning: no Docker engine answers (start dockerd)"
docker compose version >/dev/null 2>&1 || log "warning: no 'docker compose' (deploy/install-compose.sh)"
log "ready: $SANDBOX_DIR ($propagation), $WORKER_TMP, $CORES_DIR, cgroup parent $CGROUP_PARENT"

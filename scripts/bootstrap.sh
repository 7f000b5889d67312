#!/usr/bin/env bash
# Create .venv (if needed) and install exactly the hash-pinned lock into it (requirements/build.txt,
# then requirements/dev.txt, both with --require-hashes), then lbd-eval itself, editable, with
# --no-deps and without build isolation: nothing outside the lock is installed.
# Re-running is cheap: pip is skipped while the locks and pyproject.toml are unchanged since the
# last install. Regenerate the locks with scripts/lock.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "lbd-eval needs Python >= 3.11 (found: $("$PYTHON" --version 2>&1))" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  if ! "$PYTHON" -m venv .venv >/dev/null 2>&1; then
    # Debian ships venv/ensurepip separately (python3-venv); install it when we may.
    rm -rf .venv
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null
    fi
    "$PYTHON" -m venv .venv || { echo "cannot create .venv: install python3-venv" >&2; exit 1; }
  fi
fi
stamp=.venv/.lbd-installed
want=$(cat pyproject.toml requirements/build.txt requirements/dev.txt | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  log=.venv/pip-install.log
  pip=(.venv/bin/python -m pip install --disable-pip-version-check --no-input)
  # A venv that held an older lock may carry distributions the lock no longer has: start clean.
  if [ -f "$stamp" ]; then
    rm -rf .venv && "$PYTHON" -m venv .venv
  fi
  if ! { "${pip[@]}" --require-hashes --no-deps -r requirements/build.txt \
         && "${pip[@]}" --require-hashes --no-deps -r requirements/dev.txt \
         && "${pip[@]}" --no-deps --no-build-isolation -e . ; } >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "pip install failed; full log in $log" >&2
    exit 1
  fi
  # The lock lists the whole closure; pip check proves no dependency was left out.
  .venv/bin/python -m pip check >>"$log" 2>&1 || { tail -n 20 "$log" >&2; echo "the lock is incomplete (pip check); run scripts/lock.sh" >&2; exit 1; }
  echo "$want" > "$stamp"
fi

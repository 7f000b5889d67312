#!/usr/bin/env bash
# Regenerate every hash-pinned lock from its inputs, for CPython 3.11 on Linux x86-64:
#   requirements/runtime.txt  pyproject.toml's dependencies (also the compose app image's wheels)
#   requirements/dev.txt      the same plus the `dev` extra (tests, lint, types, lock tooling)
#   requirements/build.txt    pip and setuptools, which scripts/bootstrap.sh installs first
#   sandbox/image/requirements-{current,2021}.txt   the runner images' pins (from the .in files), with hashes
# Existing pins are kept unless an input needs otherwise; `scripts/lock.sh --upgrade` takes the newest
# releases pyproject.toml allows (`--upgrade-package NAME` for one). Then run scripts/test.sh and commit.
# The target is Debian bookworm's interpreter (3.11.2, glibc 2.36), the one the app image runs: pins
# that differ by Python patch release (e.g. redis's async-timeout below 3.11.3) are then included.
set -euo pipefail
cd "$(dirname "$0")/.."
UV=${UV:-.venv/bin/uv}
if [ ! -x "$UV" ]; then
  command -v uv >/dev/null || { echo "uv not found: run scripts/bootstrap.sh first (or set UV=)" >&2; exit 1; }
  UV=$(command -v uv)
fi
# The machine's pip settings (extra indexes, find-links) must not leak into a lock that others use.
unset PIP_FIND_LINKS PIP_EXTRA_INDEX_URL PIP_INDEX_URL
common=(--quiet --generate-hashes --custom-compile-command scripts/lock.sh "$@")
app=(--python-version 3.11.2 --python-platform x86_64-manylinux_2_36)
"$UV" pip compile "${common[@]}" "${app[@]}" pyproject.toml -o requirements/runtime.txt
"$UV" pip compile "${common[@]}" "${app[@]}" --extra dev -c requirements/runtime.txt pyproject.toml \
  -o requirements/dev.txt
"$UV" pip compile "${common[@]}" "${app[@]}" requirements/build.in -o requirements/build.txt
# Runner images: the .in files are the complete closure already (installed with --no-deps).
"$UV" pip compile "${common[@]}" --no-deps --python-version 3.11 --python-platform x86_64-manylinux_2_28 \
  sandbox/image/requirements-current.in -o sandbox/image/requirements-current.txt
"$UV" pip compile "${common[@]}" --no-deps --python-version 3.8 --python-platform x86_64-manylinux_2_28 \
  sandbox/image/requirements-2021.in -o sandbox/image/requirements-2021.txt
echo "locks written: requirements/{runtime,dev,build}.txt, sandbox/image/requirements-{current,2021}.txt"

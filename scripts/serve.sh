#!/usr/bin/env bash
# Set up .venv and run the server on embedded defaults (SQLite, in-process worker, 2021 competition).
# Extra arguments go to `lbd serve` (see `lbd serve --help`).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
exec .venv/bin/lbd serve "$@"

#!/usr/bin/env bash
# The whole test suite: installs and starts the services it uses (scripts/services.sh; as root on
# Debian), then style, types, layer contracts and pytest with every marker. Extra arguments go to
# pytest (e.g. `scripts/test.sh -m "not slow" tests/simulators`).
# pytest runs on as many worker processes as the machine has cores (pytest-xdist; each test file
# whole on one worker, tests/support/workers.py); LBD_TEST_WORKERS=N sets the number, 0 runs serially.
# Without root or with LBD_SERVICES=none, tests that need a missing service are skipped with the
# reason; with CI=true (or LBD_TEST_REQUIRE=docker,postgres,redis,browser) they fail instead.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/services.sh
scripts/bootstrap.sh
[ -f .lbd-services.env ] && . ./.lbd-services.env
export PATH="$PWD/.venv/bin:$PATH"
echo "== ruff";          ruff check . && ruff format --check .
echo "== mypy";          mypy simulators sandbox leaderboard server
echo "== import-linter"; lint-imports
# ROBO runner images for the docker-marked tests (skipped when the same pins/recipe are built).
echo "== runner images"; ! docker info >/dev/null 2>&1 || lbd runner build --profile all --if-missing
workers=${LBD_TEST_WORKERS:-$(nproc)}
echo "== pytest ($workers workers)"
pytest -n "$workers" --dist loadgroup --no-loadscope-reorder --durations=25 "$@"

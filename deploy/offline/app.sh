#!/bin/bash
# The lbd-eval application image (api, worker and migrate run it): the base image of
# app-base.sh plus lbd-eval itself, as one thin layer added by `docker build` (the classic
# builder, offline: its only input is the local base image). The host's pip builds the wheel of
# CONTEXT and installs it with --target into /opt/lbd-eval, next to the bundles, which the
# package finds there (simulators.bundle.default_bundle_path).
#
# Environment: IMG, RECIPE_HASH (see common.sh); BASE (required): the app-base image;
# CONTEXT (required): a copy of the source tree (`lbd images build` makes it from exactly the
# files it hashed); PIP (default: python3 -m pip).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
: "${IMG:?IMG (the tag to build) is required}"
: "${BASE:?BASE (the app-base image) is required}"
: "${CONTEXT:?CONTEXT (a copy of the source tree) is required}"
RECIPE_HASH=${RECIPE_HASH:-unknown}
DOCKER=${DOCKER:-docker}
PIP=${PIP:-python3 -m pip}
export TMPDIR=${TMPDIR:-/var/tmp}
STAGE=$(mktemp -d "$TMPDIR/lbd-app.XXXXXX")
trap 'rm -rf "$STAGE"' EXIT

# The project's own wheel, built in the copy (setuptools writes build/ next to the sources).
(cd "$CONTEXT" && $PIP wheel --quiet --no-deps --disable-pip-version-check -w "$STAGE/wheel" .)
$PIP install --quiet --no-deps --no-compile --disable-pip-version-check \
  --target "$STAGE/opt/lbd-eval" "$STAGE"/wheel/lbd_eval-*.whl
rm -rf "$STAGE/opt/lbd-eval/bin" "$STAGE/wheel"
cp -a "$CONTEXT/bundles" "$STAGE/opt/lbd-eval/bundles"
cat > "$STAGE/Dockerfile" <<DOCKERFILE
FROM $BASE
USER 0:0
COPY opt /opt
RUN ["/usr/bin/python3", "-m", "compileall", "-q", "--invalidation-mode", "unchecked-hash", "/opt/lbd-eval"]
RUN ["/usr/bin/python3", "-c", "import server.cli.main, simulators.bundle as b; b.load_bundle(b.default_bundle_path())"]
USER 10001:10001
LABEL org.lbd-eval.recipe-hash=$RECIPE_HASH org.lbd-eval.base=$BASE
DOCKERFILE
DOCKER_BUILDKIT=0 "$DOCKER" build --quiet --network none --tag "$IMG" "$STAGE" >/dev/null
"$DOCKER" run --rm --network none --read-only "$IMG" --version

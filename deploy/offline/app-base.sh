#!/bin/bash
# Base of the lbd-eval application image, built from Debian packages and PyPI wheels only:
# Debian's python3 (3.11) in a minimal bookworm rootfs plus the pinned manylinux cp311 wheels of
# requirements/runtime.txt (the project's runtime lock, installed by the host's pip with --target,
# hashes required), the user
# lbd (10001), the console-script launchers and the image's runtime configuration. It changes only
# when the pins or this recipe change; app.sh adds lbd-eval itself on top in seconds.
#
# Environment: IMG, RECIPE_HASH (see common.sh); PIP (default: python3 -m pip);
# LOCK (default: requirements/runtime.txt of the checkout).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
# shellcheck source=common.sh
. "$HERE/common.sh"
PIP=${PIP:-python3 -m pip}
LOCK=$(realpath "${LOCK:-$HERE/../../requirements/runtime.txt}")
SP=/usr/local/lib/python3.11/dist-packages
APP=/opt/lbd-eval
PIP_TARGET_FLAGS="--quiet --no-compile --no-warn-script-location --disable-pip-version-check --only-binary=:all: --python-version 3.11 --implementation cp --abi cp311"
for platform in $(grep -v '^#' "$HERE/wheel-platforms.txt"); do
  PIP_TARGET_FLAGS="$PIP_TARGET_FLAGS --platform $platform"
done

# Console-script launchers, written into the rootfs by a hook: pip --target would give them the
# shebang of the host's interpreter. The __main__ guard matters: multiprocessing's spawn start
# method (the embedded executor, the sandbox's parallel episodes) re-imports the main module.
LAUNCHERS='mkdir -p "$1/usr/local/bin"
for spec in lbd=server.cli.main:main celery=celery.__main__:main alembic=alembic.config:main uvicorn=uvicorn.main:main; do
  name=${spec%%=*}; target=${spec#*=}
  printf "#!/usr/bin/python3\nimport sys\nfrom %s import %s as _main\nif __name__ == \"__main__\":\n    sys.exit(_main())\n" "${target%%:*}" "${target##*:}" > "$1/usr/local/bin/$name"
  chmod 0755 "$1/usr/local/bin/$name"
done'

INCLUDE=python3,libstdc++6,libgcc-s1,mount,libc-bin,tzdata
HOOKS=(
  --extract-hook='echo "lbd:x:10001:10001:lbd-eval:/var/lib/lbd:/usr/sbin/nologin" >> "$1/etc/passwd"; echo "lbd:x:10001:" >> "$1/etc/group"'
  --extract-hook="$PIP install $PIP_TARGET_FLAGS --no-deps --require-hashes --target \"\$1$SP\" -r '$LOCK'"
  --extract-hook="rm -rf \"\$1$SP/bin\"; mkdir -p \"\$1$APP\"; echo '$APP' > \"\$1$SP/lbd-eval.pth\""
  --extract-hook="$LAUNCHERS"
  --extract-hook='mkdir -p "$1/var/lib/lbd/data" && chown -R 10001:10001 "$1/var/lib/lbd" && chmod 0750 "$1/var/lib/lbd/data"'
  # mmdebstrap clamps mtimes, so timestamp-based .pyc files would be stale: hash-based ones.
  --extract-hook="chroot \"\$1\" /usr/bin/python3 -m compileall -q -j0 --invalidation-mode unchecked-hash /usr/lib/python3.11 $SP >/dev/null || true"
  --extract-hook="chroot \"\$1\" /usr/bin/python3 -c 'import numpy, scipy, fastapi, uvicorn, sqlalchemy, alembic, psycopg, celery, redis, docker, matplotlib, zmq, zoneinfo, kombu.asynchronous; zoneinfo.ZoneInfo(\"UTC\")'"
)
CHANGES=(
  -c 'ENV LANG=C.UTF-8 PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 MPLBACKEND=Agg MPLCONFIGDIR=/tmp/matplotlib HOME=/var/lib/lbd LBD_DATA_DIR=/var/lib/lbd/data'
  -c 'USER 10001:10001'
  -c 'WORKDIR /var/lib/lbd'
  -c 'EXPOSE 8000'
  -c 'ENTRYPOINT ["/usr/local/bin/lbd"]'
  -c 'CMD ["--help"]'
)
build_image

#!/bin/bash
# Shared steps of the offline image recipes (sourced, not run): a Debian bookworm rootfs made by
# mmdebstrap from Debian packages only, written to a tar file, then `docker import`ed. No container
# registry is involved anywhere. Each recipe sets INCLUDE/HOOKS/CHANGES and calls build_image.
#
# Inputs (environment): IMG (tag to create, required), RECIPE_HASH (content hash recorded as the
# label org.lbd-eval.recipe-hash; `lbd images build` computes it), DOCKER (docker CLI, default
# docker), MIRROR (apt sources, default deb.debian.org bookworm + updates + security), TMPDIR.
set -euo pipefail
: "${IMG:?IMG (the tag to build) is required}"
RECIPE_HASH=${RECIPE_HASH:-unknown}
DOCKER=${DOCKER:-docker}
export TMPDIR=${TMPDIR:-/var/tmp}
MIRROR=${MIRROR:-'deb http://deb.debian.org/debian bookworm main
deb http://deb.debian.org/debian bookworm-updates main
deb http://deb.debian.org/debian-security bookworm-security main'}

# Users are written by hooks: the extract variant unpacks packages without running maintainer
# scripts, so no adduser ever runs. Every image gets root and nobody; recipes add their own.
PASSWD_HOOK='printf "root:x:0:0:root:/root:/usr/sbin/nologin\nnobody:x:65534:65534:nobody:/nonexistent:/usr/sbin/nologin\n" > "$1/etc/passwd"'
GROUP_HOOK='printf "root:x:0:\nnogroup:x:65534:\n" > "$1/etc/group"'
CLEAN_HOOK='rm -rf "$1"/var/lib/apt/lists/* "$1"/var/cache/apt/* "$1"/var/log/* "$1"/tmp/* "$1"/usr/share/man "$1"/usr/share/doc "$1"/usr/share/info'

command -v mmdebstrap >/dev/null || {
  echo "mmdebstrap is missing: apt-get install -y mmdebstrap (scripts/services.sh installs it)" >&2
  exit 1
}

# build_image: INCLUDE (comma-separated Debian packages), HOOKS (array of --extract-hook=...),
# CHANGES (array of -c Dockerfile instructions for docker import).
build_image() {
  local tar
  tar=$(mktemp "$TMPDIR/lbd-image.XXXXXX.tar")
  # shellcheck disable=SC2064
  trap "rm -f '$tar'" RETURN EXIT
  # Write the tar to a file first: a failed mmdebstrap piped into `docker import` would still tag
  # an empty image (measured; see the runner recipe).
  mmdebstrap --quiet --variant=extract --include="$INCLUDE" \
    --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/doc/*' \
    --dpkgopt='path-exclude=/usr/share/locale/*' --dpkgopt='path-exclude=/usr/share/info/*' \
    --extract-hook="$PASSWD_HOOK" --extract-hook="$GROUP_HOOK" \
    "${HOOKS[@]}" \
    --extract-hook='ldconfig -r "$1"' \
    --extract-hook="$CLEAN_HOOK" \
    bookworm "$tar" "$MIRROR"
  "$DOCKER" import \
    -c "LABEL org.lbd-eval.recipe-hash=$RECIPE_HASH" \
    -c "LABEL org.opencontainers.image.source=lbd-eval" \
    "${CHANGES[@]}" "$tar" "$IMG" >/dev/null
}

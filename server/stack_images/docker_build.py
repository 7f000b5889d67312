"""Building a stack image only when no image carries its recipe's content hash, tagging it, and
untagging old ones.

An image carrying the hash as the label ``org.lbd-eval.recipe-hash`` is reused (re-tagged), so CI
pays for a build only when an input changed. Tags: ``lbd-eval/<name>:<hash12>`` (immutable) and
``lbd-eval/<name>:latest`` (what ``docker-compose.yml`` runs by default). ``DOCKER`` names the
docker client (tests put a stand-in there).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from server.stack_images.recipes import (
    HASH_LABEL,
    RECIPES,
    ImageBuildError,
    Recipe,
    recipe_files,
    recipe_hash,
)

__all__ = ["ImageState", "build", "image_with_hash", "prune", "state_of"]


@dataclass(frozen=True)
class ImageState:
    """What ``lbd images`` knows about one recipe: its hash and the image carrying it, if any."""

    name: str
    recipe_hash: str
    tag: str
    latest: str
    image_id: str | None
    built: bool = False
    seconds: float = 0.0


def _docker() -> str:
    return os.environ.get("DOCKER", "docker")


def _run(args: Sequence[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(args), text=True, capture_output=True, check=False)


def image_with_hash(repository: str, hash_: str) -> str | None:
    """The id of a local image of ``repository`` labelled with ``hash_``, or None."""
    proc = _run(
        [
            _docker(),
            "image",
            "ls",
            "--no-trunc",
            "--filter",
            f"reference={repository}",
            "--filter",
            f"label={HASH_LABEL}={hash_}",
            "--format",
            "{{.ID}}",
        ]
    )
    if proc.returncode != 0:
        raise ImageBuildError(f"docker image ls failed: {proc.stderr.strip()}")
    ids = proc.stdout.split()
    return ids[0] if ids else None


def state_of(root: Path, recipe: Recipe) -> ImageState:
    hash_ = recipe_hash(root, recipe_files(root, recipe))
    tag = f"{recipe.repository}:{hash_[:12]}"
    return ImageState(
        name=recipe.name,
        recipe_hash=hash_,
        tag=tag,
        latest=f"{recipe.repository}:latest",
        image_id=image_with_hash(recipe.repository, hash_),
    )


def _copy_context(root: Path, files: Iterable[str], dest: Path) -> None:
    for name in files:
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / name, target)


def build(
    root: Path, recipe: Recipe, *, force: bool = False, log: Path | None = None
) -> ImageState:
    """Build ``recipe`` unless an image with its content hash exists; tag it ``latest`` either way."""
    files = recipe_files(root, recipe)
    state = state_of(root, recipe)
    started = time.monotonic()
    built = False
    if state.image_id is None or force:
        base = build(root, RECIPES[recipe.base], force=False) if recipe.base else None
        env = {
            **os.environ,
            "IMG": state.tag,
            "RECIPE_HASH": state.recipe_hash,
            "DOCKER": _docker(),
            "PIP": f"{sys.executable} -m pip",
            **({"BASE": base.tag} if base else {}),
        }
        with tempfile.TemporaryDirectory(prefix=f"lbd-{recipe.name}-", dir="/var/tmp") as tmp:
            if recipe.needs_context:
                context = Path(tmp) / "context"
                _copy_context(root, files, context)
                env["CONTEXT"] = str(context)
            log_path = log or Path(tmp) / "build.log"
            with log_path.open("w") as out:
                recipe_run = subprocess.run(
                    ["bash", str(root / recipe.script)],
                    env=env,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    check=False,
                )
            if recipe_run.returncode != 0:
                tail = "\n".join(log_path.read_text(errors="replace").splitlines()[-30:])
                raise ImageBuildError(
                    f"recipe {recipe.script} failed (exit {recipe_run.returncode}); "
                    f"last lines:\n{tail}"
                )
        built = True
        image_id = image_with_hash(recipe.repository, state.recipe_hash)
        if image_id is None:
            raise ImageBuildError(f"recipe {recipe.script} succeeded but tagged no image")
    else:
        image_id = state.image_id
    for tag in (state.tag, state.latest):
        proc = _run([_docker(), "tag", image_id, tag])
        if proc.returncode != 0:
            raise ImageBuildError(f"docker tag {tag} failed: {proc.stderr.strip()}")
    seconds = round(time.monotonic() - started, 1) if built else 0.0
    return dataclasses.replace(state, image_id=image_id, built=built, seconds=seconds)


def prune(recipe: Recipe, *, keep: int) -> list[str]:
    """Untag all but the ``keep`` newest hash-tagged images of ``recipe`` (never ``latest``).

    Every source change makes a new application image; without this they pile up. The one
    before the current is kept by default, for a rollback. An image a container still uses is
    left alone (``docker rmi`` refuses), so pruning never breaks a running stack.
    """
    proc = _run(
        [_docker(), "image", "ls", recipe.repository, "--format", "{{.Tag}} {{.ID}} {{.CreatedAt}}"]
    )
    if proc.returncode != 0:
        raise ImageBuildError(f"docker image ls failed: {proc.stderr.strip()}")
    rows = [
        row for row in (line.split(" ", 2) for line in proc.stdout.splitlines()) if len(row) == 3
    ]
    latest_ids = {image_id for tag, image_id, _ in rows if tag == "latest"}
    hashed = [
        row for row in rows if len(row[0]) == 12 and all(c in "0123456789abcdef" for c in row[0])
    ]
    hashed.sort(key=lambda row: row[2], reverse=True)
    kept: list[str] = []
    removed = []
    for tag, image_id, _ in hashed:
        if image_id in latest_ids or image_id in kept or len(kept) < keep:
            if image_id not in kept:
                kept.append(image_id)
            continue
        if _run([_docker(), "rmi", f"{recipe.repository}:{tag}"]).returncode == 0:
            removed.append(f"{recipe.repository}:{tag}")
    return removed

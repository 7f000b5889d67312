"""What each stack image is built from: its recipe script, its pins and, for the application
image, the source tree and bundles; the content hash of those inputs identifies the image.

No container registry is reachable from our machines (and none from an air-gapped competition
host), so every image the compose stack runs is made from Debian packages and PyPI wheels only:
``deploy/offline/<name>.sh`` writes a minimal bookworm rootfs with mmdebstrap and ``docker import``s
it (the technique of the runner image).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import subprocess
import tarfile
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import click

__all__ = [
    "APP_BASE_INPUTS",
    "APP_SOURCES",
    "COMMON_INPUTS",
    "HASH_LABEL",
    "RECIPES",
    "REPOSITORY",
    "SKIPPED_PARTS",
    "SKIPPED_SUFFIXES",
    "STACK_IMAGES",
    "ImageBuildError",
    "Recipe",
    "checkout_root",
    "recipe_files",
    "recipe_hash",
    "source_tree",
]

HASH_LABEL = "org.lbd-eval.recipe-hash"
REPOSITORY = "lbd-eval"
#: files and directories (relative to the checkout) whose content every recipe depends on
COMMON_INPUTS = ("deploy/offline/common.sh",)
#: what the application image is built from (hashed and copied into the build context)
APP_SOURCES = (
    "simulators",
    "sandbox",
    "leaderboard",
    "server",
    "migrations",
    "bundles",
    "pyproject.toml",
    "README.md",
)
SKIPPED_PARTS = {"__pycache__", ".mypy_cache", ".pytest_cache", ".ruff_cache", "build"}
SKIPPED_SUFFIXES = (".pyc", ".pyo")


@dataclass(frozen=True)
class Recipe:
    """One image we know how to build offline."""

    name: str
    script: str
    inputs: tuple[str, ...]
    #: the application image needs a copy of the source tree as its build context
    needs_context: bool = False
    #: the recipe whose image this one is built on (passed to the script as BASE)
    base: str | None = None

    @property
    def repository(self) -> str:
        return f"{REPOSITORY}/{self.name}"


APP_BASE_INPUTS = (
    "deploy/offline/app-base.sh",
    "requirements/runtime.txt",
    "deploy/offline/wheel-platforms.txt",
)
RECIPES: dict[str, Recipe] = {
    # Debian's python3 and the pinned wheels: rebuilt only when the pins or the recipe change.
    "app-base": Recipe("app-base", "deploy/offline/app-base.sh", APP_BASE_INPUTS),
    # lbd-eval itself, one thin layer on app-base: rebuilt on every source change, in seconds.
    "app": Recipe(
        "app",
        "deploy/offline/app.sh",
        ("deploy/offline/app.sh", *APP_BASE_INPUTS, *APP_SOURCES),
        needs_context=True,
        base="app-base",
    ),
    "postgres": Recipe(
        "postgres",
        "deploy/offline/postgres.sh",
        (
            "deploy/offline/postgres.sh",
            "deploy/entrypoints/postgres-entrypoint.sh",
            "deploy/entrypoints/postgres-healthcheck.sh",
        ),
    ),
    "redis": Recipe(
        "redis",
        "deploy/offline/redis.sh",
        (
            "deploy/offline/redis.sh",
            "deploy/entrypoints/redis-entrypoint.sh",
            "deploy/entrypoints/redis-healthcheck.sh",
        ),
    ),
}
#: what `lbd images build` builds without arguments: the images docker-compose.yml runs
STACK_IMAGES = ("app", "postgres", "redis")


class ImageBuildError(click.ClickException):
    """A recipe failed or its inputs are missing; the message says which and where."""


def checkout_root() -> Path:
    """The source checkout the recipes live in (``lbd images`` needs one, not just a wheel)."""
    root = Path(__file__).resolve().parents[2]
    if not (root / "deploy" / "offline" / "common.sh").is_file():
        raise ImageBuildError(
            f"no deploy/offline recipes under {root}: run `lbd images` from a source checkout "
            "of lbd-eval (an installed wheel does not carry them)"
        )
    return root


@contextlib.contextmanager
def source_tree(root: Path, revision: str | None) -> Iterator[Path]:
    """The tree to build from: the working tree as it is, or a commit exported with git archive.

    Building from a commit (``--source HEAD``, a release tag) ignores uncommitted edits: in a
    working tree shared with others, or for a release, the image is then exactly the commit.
    """
    if revision is None:
        yield root
        return
    paths = sorted({*COMMON_INPUTS, *(p for r in RECIPES.values() for p in (r.script, *r.inputs))})
    with tempfile.TemporaryDirectory(prefix="lbd-source-", dir="/var/tmp") as tmp:
        listed = subprocess.run(
            ["git", "-C", str(root), "ls-tree", "-r", "-z", "--name-only", revision, "--", *paths],
            capture_output=True,
            check=False,
        )
        present = [n for n in listed.stdout.decode().split("\0") if n]
        archive = subprocess.run(
            ["git", "-C", str(root), "archive", "--format=tar", revision, "--", *present],
            capture_output=True,
            check=False,
        )
        if listed.returncode != 0 or archive.returncode != 0:
            error = (listed.stderr or archive.stderr).decode(errors="replace").strip()
            raise ImageBuildError(f"cannot export {revision}: {error}")
        with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
            tar.extractall(tmp, filter="tar")
        yield Path(tmp)


def _listed_files(root: Path, paths: Sequence[str]) -> list[str]:
    """Files under ``paths``: git's tracked and untracked-but-not-ignored files, else a walk."""
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "ls-files", "-z", "-co", "--exclude-standard", "--", *paths],
            check=True,
            capture_output=True,
        ).stdout
        names = [n for n in out.decode().split("\0") if n]
    except (OSError, subprocess.CalledProcessError):
        names = []
        for path in paths:
            base = root / path
            if base.is_file():
                names.append(path)
            for file in base.rglob("*") if base.is_dir() else ():
                if file.is_file():
                    names.append(file.relative_to(root).as_posix())
    return sorted(
        n
        for n in set(names)
        if not SKIPPED_PARTS.intersection(Path(n).parts)
        and not n.endswith(SKIPPED_SUFFIXES)
        and (root / n).is_file()
    )


def recipe_files(root: Path, recipe: Recipe) -> list[str]:
    """Every file whose content the image depends on, relative to ``root``, sorted."""
    inputs = (*COMMON_INPUTS, *recipe.inputs)
    missing = [p for p in inputs if not (root / p).exists()]
    if missing:
        raise ImageBuildError(f"recipe {recipe.name}: missing inputs {', '.join(missing)}")
    return _listed_files(root, inputs)


def recipe_hash(root: Path, files: Iterable[str]) -> str:
    """sha256 over (path, executable bit, content) of ``files``: the image's identity."""
    digest = hashlib.sha256(b"lbd-eval image recipe v1\0")
    for name in files:
        path = root / name
        digest.update(name.encode() + b"\0")
        digest.update(b"x" if os.access(path, os.X_OK) else b"-")
        file_digest = hashlib.sha256()
        with path.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                file_digest.update(chunk)
        digest.update(file_digest.digest())
    return digest.hexdigest()

"""``lbd images``: build the deployment's container images offline, skipping what is built already.

No container registry is reachable from our machines (and none from an air-gapped competition
host), so every image the compose stack runs is made from Debian packages and PyPI wheels only:
``deploy/offline/<name>.sh`` writes a minimal bookworm rootfs with mmdebstrap and ``docker import``s
it (the technique of the runner image). This module decides *whether* to run a recipe: each image
is identified by a content hash of its recipe, its pins and, for the application image, the
source tree and bundles that go into it. An image carrying that hash as the label
``org.lbd-eval.recipe-hash`` is reused (re-tagged), so CI pays for a build only when an input
changed. Tags: ``lbd-eval/<name>:<hash12>`` (immutable) and ``lbd-eval/<name>:latest`` (what
``docker-compose.yml`` runs by default).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import click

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


# -- CLI ----------------------------------------------------------------------------------------


def _selected(names: Sequence[str]) -> list[Recipe]:
    unknown = [n for n in names if n not in RECIPES]
    if unknown:
        raise click.BadParameter(
            f"unknown image {', '.join(unknown)} (known: {', '.join(RECIPES)})", param_hint="NAME"
        )
    return [RECIPES[n] for n in (names or STACK_IMAGES)]


SOURCE_OPTION = click.option(
    "--source",
    metavar="REV",
    default=None,
    help="Build from this git commit (e.g. HEAD, a tag) instead of the working tree as it is.",
)


@click.group()
def images() -> None:
    """Build the compose stack's images (app, postgres, redis) offline."""


@images.command("build")
@click.argument("names", nargs=-1, metavar="[NAME]...")
@click.option("--force", is_flag=True, help="Rebuild even when an image with the same hash exists.")
@click.option(
    "--keep",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Hash-tagged images to keep per repository (the newest; older ones are untagged).",
)
@SOURCE_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object per image.")
def build_command(
    names: tuple[str, ...], force: bool, keep: int, source: str | None, as_json: bool
) -> None:
    """Build the images NAME (default: app, postgres, redis), skipping any whose hash is built.

    Needs a Docker engine, mmdebstrap, and the Debian mirror and PyPI (or their local mirrors);
    no container registry. Tags lbd-eval/NAME:HASH12 and lbd-eval/NAME:latest.
    """
    with source_tree(checkout_root(), source) as root:
        for recipe in _selected(names):
            _build_one(root, recipe, force=force, keep=keep, as_json=as_json)


def _build_one(root: Path, recipe: Recipe, *, force: bool, keep: int, as_json: bool) -> None:
    if not as_json:
        click.echo(f"{recipe.repository}: ", nl=False)
    state = build(root, recipe, force=force)
    for built in (recipe, *([RECIPES[recipe.base]] if recipe.base else [])):
        prune(built, keep=keep)
    if as_json:
        click.echo(json.dumps(asdict(state)))
    else:
        how = f"built in {state.seconds:.0f} s" if state.built else "up to date"
        click.echo(f"{how}, {state.tag} = {state.latest} ({state.image_id})")


@images.command("status")
@click.argument("names", nargs=-1, metavar="[NAME]...")
@SOURCE_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object per image.")
def status_command(names: tuple[str, ...], source: str | None, as_json: bool) -> None:
    """Show each image's content hash and whether an image with that hash exists (exit 1 if not)."""
    missing = False
    with source_tree(checkout_root(), source) as root:
        states = [state_of(root, recipe) for recipe in _selected(names)]
    for state in states:
        missing |= state.image_id is None
        if as_json:
            click.echo(json.dumps(asdict(state)))
        else:
            click.echo(f"{state.tag}: {state.image_id or 'not built'}")
    sys.exit(1 if missing else 0)

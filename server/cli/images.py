"""``lbd images``: build the deployment's container images offline, skipping what is built already.

No container registry is reachable from our machines (and none from an air-gapped competition
host), so every image the compose stack runs is made from Debian packages and PyPI wheels only:
``deploy/offline/<name>.sh`` writes a minimal bookworm rootfs with mmdebstrap and ``docker import``s
it (the technique of the runner image). Each image is identified by a content hash of its recipe,
its pins and, for the application image, the source tree and bundles that go into it
(:mod:`server.stack_images.recipes`); an image with that hash is reused rather than rebuilt
(:mod:`server.stack_images.docker_build`).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import click

from server.stack_images.docker_build import build, prune, state_of
from server.stack_images.recipes import RECIPES, STACK_IMAGES, Recipe, checkout_root, source_tree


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

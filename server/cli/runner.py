"""``lbd runner``: build the ROBO controller images offline, and clean up orphaned controllers.

``lbd runner build`` follows :mod:`sandbox.image.build` (mmdebstrap + pinned wheels + ``docker
import``; needs root, mmdebstrap, a Docker engine, the Debian mirror and PyPI) and prints the image
digest. ``--if-missing`` reuses an image built from the same pins and recipe (the test script's
cache). ``lbd runner reap`` removes controller containers whose worker is gone.
"""

from __future__ import annotations

import sys

import click

from sandbox.image.build import BuildError, build_runner_image
from sandbox.images import PROFILE_NAMES, ProfileName


@click.group()
def runner() -> None:
    """Runner images and controller containers."""


@runner.command("build")
@click.option(
    "--profile",
    type=click.Choice([*PROFILE_NAMES, "all"]),
    default="current",
    show_default=True,
    help="current: Python 3.11 with today's pins; 2021: Python 3.8 with the 2021 library versions.",
)
@click.option("--tag", default=None, help="Image tag (default: lbd-runner:<profile>).")
@click.option("--if-missing", is_flag=True, help="Skip the build when the same recipe is built.")
def build(profile: str, tag: str | None, if_missing: bool) -> None:
    """Build a runner image from local material only and print its digest."""
    profiles: list[ProfileName] = list(PROFILE_NAMES) if profile == "all" else [profile]  # type: ignore[list-item]
    if tag is not None and len(profiles) > 1:
        raise click.UsageError("--tag names one image; use it with a single --profile")
    for name in profiles:
        try:
            built = build_runner_image(
                name, tag=tag, if_missing=if_missing, log=lambda m: click.echo(m, err=True)
            )
        except BuildError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(1)
        state = "built" if built.built else "up to date"
        click.echo(f"{built.tag} {built.image_id} ({state}; recipe {built.recipe_tag})")


@runner.command("reap")
def reap() -> None:
    """Remove controller containers and working directories whose owner process is gone."""
    from sandbox.runners.docker import docker_client
    from sandbox.runners.reaper import Reaper
    from sandbox.runners.workdir import DEFAULT_TMPFS_ROOT

    removed = Reaper(docker_client(), DEFAULT_TMPFS_ROOT).reap_orphans()
    click.echo(f"removed {removed} orphaned controller container(s)")

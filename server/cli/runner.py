"""``lbd runner``: build or import the ROBO controller images, and clean up orphaned controllers.

``lbd runner build`` follows :mod:`sandbox.image.build` (mmdebstrap + pinned wheels or Debian's R
packages + ``docker import``; needs root, mmdebstrap, a Docker engine, the Debian mirror and PyPI)
and prints the image digest; ``--profile all`` builds current, 2021 and r. ``--if-missing`` reuses
an image built from the same pins and recipe (the test script's cache). ``lbd runner import``
follows :mod:`sandbox.image.imported`: an organizer-vetted ``docker save`` tar for a runtime that
cannot be built here, flattened so that only our configuration remains, its digest recorded in the
allowlist file. ``lbd runner reap`` removes controller containers whose worker is gone.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from sandbox.image.build import BuildError, build_runner_image
from sandbox.images import PROFILE_NAMES, RUNTIMES, ProfileName


@click.group()
def runner() -> None:
    """Runner images and controller containers."""


@runner.command("build")
@click.option(
    "--profile",
    type=click.Choice([*PROFILE_NAMES, "all"]),
    default="current",
    show_default=True,
    help="current: Python 3.11 with today's pins; 2021: Python 3.8 with the 2021 library "
    "versions; r: Debian's R with jsonlite, pbdZMQ and an rzmq-compatible package; all: the three.",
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


@runner.command("import")
@click.argument("tarball", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--name",
    required=True,
    help="The runner profile it becomes (tag lbd-imported:NAME), e.g. julia: the name the "
    "competition's image policy gives the runtime.",
)
@click.option(
    "--runtime",
    type=click.Choice(sorted(RUNTIMES)),
    default="python",
    show_default=True,
    help="The language its controllers are written in (the interpreter start.sh names).",
)
@click.option(
    "--image", "source", default=None, help="Which image of the tar, if it holds several."
)
@click.option(
    "--accepts",
    multiple=True,
    help="A metadata image name (fnmatch pattern) that runs on it; repeatable.",
)
@click.option(
    "--env",
    "env",
    multiple=True,
    help="NAME=VALUE added to the controller's environment (the image's own ENV is dropped); "
    "repeatable, e.g. --env PATH=/opt/julia/bin:/usr/bin:/bin.",
)
@click.option(
    "--allowlist",
    type=click.Path(dir_okay=False, path_type=Path),
    envvar="LBD_RUNNER_ALLOWLIST",
    required=True,
    help="The organizer's allowlist file to record it in (created if missing); default: "
    "$LBD_RUNNER_ALLOWLIST, the file lbd serve and the workers read.",
)
def import_(
    tarball: Path,
    name: str,
    runtime: str,
    source: str | None,
    accepts: tuple[str, ...],
    env: tuple[str, ...],
    allowlist: Path,
) -> None:
    """Import an organizer-vetted image (a `docker save` tar) as a runner profile."""
    from sandbox.image.imported import import_image

    environment = {}
    for item in env:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise click.BadParameter(f"{item!r}: expected NAME=VALUE", param_hint="--env")
        environment[key] = value
    try:
        result = import_image(
            tarball,
            name,
            allowlist=allowlist,
            runtime=runtime,
            environment=environment,
            accepts=accepts,
            source=source,
            log=lambda m: click.echo(m, err=True),
        )
    except (BuildError, ValueError, OSError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(1)
    image = result.image
    click.echo(f"{image.tag} {image.digest} (from {result.source}; runtime {image.runtime})")
    names = ", ".join(result.accepts) if result.accepts else "none yet (use --accepts)"
    click.echo(f"recorded in {result.allowlist}; metadata names that run on it: {names}")
    click.echo("lbd serve and the workers read the allowlist at start: restart them to use it")


@runner.command("reap")
def reap() -> None:
    """Remove controller containers and working directories whose owner process is gone."""
    from sandbox.runners.docker import docker_client
    from sandbox.runners.reaper import Reaper
    from sandbox.runners.workdir import DEFAULT_TMPFS_ROOT

    removed = Reaper(docker_client(), DEFAULT_TMPFS_ROOT).reap_orphans()
    click.echo(f"removed {removed} orphaned controller container(s)")

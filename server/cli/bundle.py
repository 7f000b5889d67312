"""``lbd bundle``: check a competition bundle and (for maintainers) write its manifest."""

from __future__ import annotations

from pathlib import Path

import click

from simulators.bundle import BundleError, default_bundle_path, load_bundle, write_manifest


@click.group()
def bundle() -> None:
    """Inspect and verify competition bundles."""


@bundle.command("verify")
@click.argument("path", type=click.Path(path_type=Path), default=default_bundle_path)
def verify(path: Path) -> None:
    """Check every file of the bundle at PATH against its manifest and load both tracks."""
    try:
        loaded = load_bundle(path)
        loaded.verify()
        chem, robo = loaded.chem, loaded.robo
    except BundleError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(
        f"{loaded.name}: ok, checksum {loaded.checksum}; chem {len(chem.systems)} systems / "
        f"{len(chem.instances)} instances; robo {len(robo.systems)} robots / "
        f"{len(robo.trajectories)} trajectories"
    )


@bundle.command("manifest")
@click.argument("path", type=click.Path(exists=True, file_okay=False, path_type=Path))
def manifest(path: Path) -> None:
    """(Re)write MANIFEST.sha256 of the bundle directory PATH."""
    click.echo(str(write_manifest(path)))

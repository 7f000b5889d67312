"""``lbd bundle``: verify a competition bundle, write its manifest, generate and check new editions.

* ``verify PATH``: every problem of the bundle's structure and content, as ``file: place: rule``
  (:mod:`simulators.bundle_verify`), plus the phase budgets (:mod:`sandbox.bundle_budgets`).
* ``manifest PATH``: (re)write ``MANIFEST.sha256`` after editing a bundle by hand.
* ``new OUT --from BUNDLE --seed N``: a new edition (:mod:`simulators.editions.generate`).
* ``check PATH``: the zero input and the oracle on every instance and target
  (:mod:`simulators.editions.check`).

Exit codes: 0 done (verify: no problem); 1 the bundle has problems or cannot be read; 2 bad options.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import click

from sandbox.bundle_budgets import check_budgets
from simulators.bundle import Bundle, BundleError, default_bundle_path, load_bundle, write_manifest
from simulators.bundle_verify import verify_bundle
from simulators.names import TRACKS, track_name


@click.group()
def bundle() -> None:
    """Inspect, verify, generate and check competition bundles."""


@bundle.command("verify")
@click.argument("path", type=click.Path(path_type=Path), default=default_bundle_path)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def verify(path: Path, as_json: bool) -> None:
    """Check the structure and content of every file of the bundle at PATH."""
    report = verify_bundle(path, extra=[check_budgets])
    summary: dict[str, Any] = {"path": str(path), "ok": report.ok, "problems": report.lines()}
    if report.ok:
        loaded = load_bundle(path)
        chem, robo = loaded.chem, loaded.robo
        summary.update(
            name=loaded.name,
            title=loaded.title,
            checksum=loaded.checksum,
            chem={"systems": len(chem.systems), "instances": len(chem.instances)},
            robo={"robots": len(robo.systems), "trajectories": len(robo.trajectories)},
        )
    if as_json:
        click.echo(json.dumps(summary))
    elif report.ok:
        click.echo(
            f"{summary['name']}: ok, checksum {summary['checksum']}; chem {len(chem.systems)} "
            f"systems / {len(chem.instances)} instances; robo {len(robo.systems)} robots / "
            f"{len(robo.trajectories)} trajectories"
        )
    else:
        for line in report.lines():
            click.echo(line, err=True)
    if not report.ok:
        raise SystemExit(1)


@bundle.command("manifest")
@click.argument("path", type=click.Path(exists=True, file_okay=False, path_type=Path))
def manifest(path: Path) -> None:
    """(Re)write MANIFEST.sha256 of the bundle directory PATH."""
    click.echo(str(write_manifest(path)))


def _load(path: Path) -> Bundle:
    try:
        loaded = load_bundle(path)
        _ = loaded.chem, loaded.robo
    except BundleError as exc:
        raise click.ClickException(str(exc)) from None
    return loaded


@bundle.command("new")
@click.argument("out", type=click.Path(path_type=Path))
@click.option(
    "--from", "source", type=click.Path(file_okay=False, path_type=Path),
    default=default_bundle_path, show_default="the shipped lbd2021",
    help="The bundle whose structure and numerics the edition follows.",
)  # fmt: skip
@click.option("--seed", type=int, required=True, help="Same seed, same bundle (byte for byte).")
@click.option("--chem-systems", type=int, default=12, show_default=True)
@click.option("--robots", type=int, default=24, show_default=True)
@click.option(
    "--hide", multiple=True, metavar="TRACK:NAME[,NAME...]",
    help="Hide state variables from participants: chem:Z9,Z13 (species, SPEC.md 1.1) or "
    "robo:dX1,dY1 (observation columns); repeatable.",
)  # fmt: skip
@click.option("--slug", default=None, help="The competition's slug (default: edition-SEED).")
@click.option("--title", default=None, help="The competition's title.")
@click.option("--chem-instances", type=int, default=50, show_default=True, help="Per system.")
@click.option("--chem-training", type=int, default=20, show_default=True, help="Per system.")
@click.option("--robo-training", type=int, default=50, show_default=True, help="Per robot.")
@click.option("--jobs", type=int, default=1, show_default=True, help="Robots built in parallel.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object at the end.")
def new(
    out: Path,
    source: Path,
    seed: int,
    chem_systems: int,
    robots: int,
    hide: tuple[str, ...],
    slug: str | None,
    title: str | None,
    chem_instances: int,
    chem_training: int,
    robo_training: int,
    jobs: int,
    as_json: bool,
) -> None:
    """Generate a new edition into OUT, following the bundle --from (default lbd2021)."""
    from simulators.editions.generate import EditionError, EditionOptions, new_edition, parse_hide
    from simulators.editions.robo_edition import RoboEditionError
    from simulators.editions.targets import TargetError

    try:
        hide_chem, hide_robo = parse_hide(hide)
        options = EditionOptions(
            seed=seed, chem_systems=chem_systems, robots=robots, chem_instances=chem_instances,
            chem_training=chem_training, robo_training=robo_training, hide_chem=hide_chem,
            hide_robo=hide_robo, slug=slug, title=title, jobs=jobs,
        )  # fmt: skip
        origin = _load(source)
        started = time.perf_counter()
        made = new_edition(out, origin, options, progress=lambda m: click.echo(m, err=True))
    except EditionError as exc:
        raise click.UsageError(str(exc)) from None
    except (RoboEditionError, TargetError) as exc:  # nothing is written in OUT then
        raise click.ClickException(f"no edition made: {exc}") from None
    seconds = time.perf_counter() - started
    summary = {
        "path": str(out),
        "name": made.name,
        "checksum": made.checksum,
        "seconds": seconds,
        "chem": {"systems": len(made.chem.systems), "instances": len(made.chem.instances)},
        "robo": {"robots": len(made.robo.systems), "trajectories": len(made.robo.trajectories)},
    }
    if as_json:
        click.echo(json.dumps(summary))
    else:
        click.echo(
            f"{made.name}: written to {out} in {seconds:.1f} s, checksum {made.checksum}; "
            f"chem {len(made.chem.systems)} systems / {len(made.chem.instances)} instances; "
            f"robo {len(made.robo.systems)} robots / {len(made.robo.trajectories)} trajectories"
        )


@bundle.command("check")
@click.argument("path", type=click.Path(path_type=Path), default=default_bundle_path)
@click.option("--track", type=click.Choice([*TRACKS, "all"]), default="all", show_default=True)
@click.option(
    "--chem-iterations", type=click.IntRange(0, 50), default=6, show_default=True,
    help="Steps of the CHEM oracle's search (0: best of its starting controls).",
)  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def check(path: Path, track: str, chem_iterations: int, as_json: bool) -> None:
    """Score the zero input and the oracle on every CHEM instance and ROBO target of PATH."""
    from simulators.editions.check import check_bundle, report_lines

    loaded = _load(path)
    tracks = TRACKS if track == "all" else (track_name(track),)
    report = check_bundle(
        loaded, tracks=tracks, chem_iterations=chem_iterations,
        progress=lambda m: click.echo(m, err=True),
    )  # fmt: skip
    if as_json:
        click.echo(json.dumps(report.as_dict()))
    else:
        for line in report_lines(report):
            click.echo(line)

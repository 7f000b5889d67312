"""``lbd score chem FILE``: score one CHEM submission against the bundled competition, locally.

Human output starts with the phase score at the 4 decimals the 2021 evaluator printed, then a
per-system table (score, J_dev, J_ctrl) and any warnings. ``--json`` prints one JSON object on
stdout instead (full precision). FILE may also be a submission directory: as in 2021, its first
``*.csv`` (sorted, recursive) is scored; or a zip holding one CSV (the 2021 starter kit's
``submission.zip``), which is scored like that CSV, with the upload's zip checks.

Exit codes (:mod:`server.cli.score`): 0 scored; 2 invalid submission (the reason on stderr; with
``--json`` the JSON still goes to stdout); 1 internal failure (bundle broken, solver failure).
"""

from __future__ import annotations

import json
import sys
import time
import traceback
from pathlib import Path
from typing import Any, NoReturn, cast

import click

from sandbox.chem_upload import chem_csv
from sandbox.verdicts import Verdict
from server.cli.score import EXIT_INTERNAL, EXIT_INVALID, EXIT_SCORED
from simulators import blas
from simulators.bundle import BundleError, PhaseName, default_bundle_path, load_bundle
from simulators.chem.model import SimulationError
from simulators.chem.scoring import METHODS, ChemScore, Method, score_controls
from simulators.chem.submission import (
    DEFAULT_MAX_BYTES,
    find_submission_file,
    parse_submission,
    read_submission_file,
)
from simulators.errors import SubmissionError, SubmissionWarning

PRINTED_DECIMALS = 4


def _warning_lines(warnings: tuple[SubmissionWarning, ...]) -> list[str]:
    lines = []
    for w in warnings:
        where = "; ".join(loc.describe() for loc in w.locations)
        lines.append(f"warning {w.rule}: {w.message}" + (f" (first: {where})" if where else ""))
    return lines


def _table(score: ChemScore) -> list[str]:
    d = PRINTED_DECIMALS
    lines = [f"{'system':<12} {'phase':<11} {'score':>8} {'J_dev':>8} {'J_ctrl':>8}"]
    for s in score.systems:
        lines.append(
            f"{s.name:<12} {s.phase:<11} {s.score:>8.{d}f} {s.j_dev:>8.{d}f} {s.j_ctrl:>8.{d}f}"
        )
    lines.append(
        f"{'mean':<12} {score.phase:<11} {score.score:>8.{d}f} {score.j_dev_mean:>8.{d}f} "
        f"{score.j_ctrl_mean:>8.{d}f}"
    )
    return lines


def _emit(as_json: bool, payload: dict[str, Any]) -> None:
    if as_json:
        click.echo(json.dumps(payload))


def _fail(
    as_json: bool,
    payload: dict[str, Any],
    verdict: Verdict,
    error: object,
    code: int,
    warnings: list[dict[str, Any]] | None = None,
) -> NoReturn:
    """End without a score: the JSON keeps every contract key (score null, no systems)."""
    _emit(
        as_json,
        {
            **payload,
            "verdict": verdict.value,
            "score": None,
            "systems": [],
            "warnings": warnings or [],
            "error": error,
        },
    )
    sys.exit(code)


@click.command("chem")
@click.argument("file", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--phase",
    type=click.Choice(["validation", "final", "all"]),
    default="final",
    show_default=True,
    help="Which systems to score (final = the published 2021 leaderboard).",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option(
    "--bundle",
    "bundle_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Competition bundle directory (default: the shipped 2021 bundle).",
)
@click.option(
    "--method",
    type=click.Choice(METHODS),
    default="lockstep",
    show_default=True,
    help="Simulator: lockstep (fast) or solve_ivp (the per-instance reference); same scores.",
)
def chem(file: Path, phase: PhaseName, as_json: bool, bundle_dir: Path | None, method: str) -> None:
    """Score the CHEM submission FILE (a CSV, a zip holding one, or a directory holding one)."""
    payload: dict[str, Any] = {"track": "chem", "phase": phase, "file": str(file)}
    try:
        _score(file, phase, as_json, bundle_dir, cast(Method, method), payload)
    except Exception as exc:  # an internal failure: report it, never a traceback-less crash
        traceback.print_exc()
        _fail(as_json, payload, Verdict.PLATFORM_ERROR, repr(exc), EXIT_INTERNAL)


def _score(
    file: Path,
    phase: PhaseName,
    as_json: bool,
    bundle_dir: Path | None,
    method: Method,
    payload: dict[str, Any],
) -> NoReturn:
    try:
        bundle = load_bundle(bundle_dir or default_bundle_path())
        track = bundle.chem
    except BundleError as exc:
        click.echo(f"error: {exc}", err=True)
        _fail(as_json, payload, Verdict.PLATFORM_ERROR, str(exc), EXIT_INTERNAL)
    payload["bundle"] = {"name": bundle.name, "checksum": bundle.checksum}
    try:
        payload["numerics"] = blas.provenance()
    except blas.BlasPinError as exc:
        click.echo(f"error: {exc}", err=True)
        _fail(as_json, payload, Verdict.PLATFORM_ERROR, str(exc), EXIT_INTERNAL)
    try:
        path = find_submission_file(file) if file.is_dir() else file
        payload["file"] = str(path)
        csv = chem_csv(read_submission_file(path), filename=path.name, max_bytes=DEFAULT_MAX_BYTES)
        if csv.archive is not None:
            payload["csv"] = csv.filename
        submission = parse_submission(csv.data, track, filename=csv.filename)
    except SubmissionError as exc:
        click.echo(f"invalid submission: {exc}", err=True)
        _fail(as_json, payload, Verdict.INVALID_SUBMISSION, exc.as_dict(), EXIT_INVALID)
    warnings = [{"rule": "upload", "message": w} for w in csv.warnings]
    warnings += [w.as_dict() for w in submission.warnings]
    started = time.perf_counter()
    try:
        score = score_controls(track, submission.controls, phase, method=method)
    except SimulationError as exc:
        click.echo(f"simulation failed: {exc}", err=True)
        _fail(as_json, payload, Verdict.SIMULATION_DIVERGED, str(exc), EXIT_INTERNAL, warnings)
    seconds = time.perf_counter() - started
    if as_json:
        result = score.as_dict(instances=False)
        _emit(
            True,
            {
                **payload,
                **result,
                "verdict": Verdict.SCORED.value,
                "score_printed": f"{score.score:.{PRINTED_DECIMALS}f}",
                "warnings": warnings,
                "scoring_seconds": seconds,
            },
        )
    else:
        click.echo(f"CHEM {phase} score: {score.score:.{PRINTED_DECIMALS}f}")
        click.echo("")
        for line in _table(score):
            click.echo(line)
        for note in csv.warnings:
            click.echo(f"warning upload: {note}")
        for line in _warning_lines(submission.warnings):
            click.echo(line)
    sys.exit(EXIT_SCORED)

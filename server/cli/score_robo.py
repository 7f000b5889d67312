"""``lbd score robo PATH``: run one ROBO controller through every trajectory of a phase, locally.

PATH is a submission directory, a zip or a ``controller.py``. The controller runs in a Docker
container when an engine answers and the runner image exists (``--runner auto``, the default),
or as a local subprocess (``--runner local``: NOT isolated, for your own code only).

Human output starts with the phase score at the 3 decimals the 2021 evaluator printed, then the
means per robot kind and per system (loss, deviation, scaled deviation, control, scaled control),
the Controller-Runtime and any warnings. ``--json`` prints one JSON object on stdout instead
(full precision, with provenance).

Budgets are the phase's 2021 defaults (first answer 16 s, later answers 80 ms, 32 s per
trajectory) of the controller's own time (its CPU and its own waits, not the machine's: see
:mod:`sandbox.timing`); ``--budget NAME=VALUE`` overrides one field of
:class:`sandbox.budgets.Budgets` (repeatable, e.g. ``--budget step_answer_s=0.2 --budget
backstop_factor=20``), as a phase's budgets do on the server. ``--strict-2021`` keeps the 2021
wall-clock rule. Each job runs on a core taken from the host-wide allocator (``--cores``,
:mod:`sandbox.cores`), like the server's workers. The ``metadata`` image name selects the runner
profile by the bundle's image policy, with ``--allowlist`` (default ``$LBD_RUNNER_ALLOWLIST``)
added as on the server.

Exit codes (:mod:`server.cli.score`): 0 scored; 2 the submission is invalid or its controller
failed (crash, timeout, bad reply: the verdict and where on stderr); 1 internal failure
(platform error, broken bundle).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import click

from sandbox.budgets import Budgets
from sandbox.cores import DEFAULT_LOCK_DIR, CorePlan
from sandbox.evaluate import RoboEvaluation, evaluate_robo
from sandbox.images import ImageAllowlist
from sandbox.runners.logs import printable
from sandbox.runners.names import REQUESTED_RUNNERS
from sandbox.verdicts import Verdict
from server.cli.score import EXIT_INTERNAL, EXIT_INVALID, EXIT_SCORED
from server.services.jsonsafe import json_safe
from simulators.bundle import BundleError, PhaseName, default_bundle_path, load_bundle
from simulators.robo.scoring import TERMS, LossMeans

PRINTED_DECIMALS = 3
_HEADERS = ("loss", "dev", "scaled_dev", "ctrl", "scaled_ctrl")


def _table(title: str, groups: Mapping[str, LossMeans]) -> list[str]:
    width = max([len(title), *(len(name) for name in groups)])
    lines = [f"{title:<{width}} {'n':>4} " + " ".join(f"{h:>11}" for h in _HEADERS)]
    for name, means in groups.items():
        values = " ".join(f"{getattr(means, term):>11.{PRINTED_DECIMALS}f}" for term in TERMS)
        lines.append(f"{name:<{width}} {means.n_trajectories:>4} {values}")
    return lines


def _human(evaluation: RoboEvaluation) -> None:
    score = evaluation.robo_score
    assert score is not None
    click.echo(f"ROBO {evaluation.phase} score: {score.score:.{PRINTED_DECIMALS}f}")
    click.echo(f"Controller-Runtime: {evaluation.controller_seconds:.1f} s")
    click.echo(
        f"Controller own time: {evaluation.provenance.get('own_seconds', 0.0):.1f} s, "
        f"platform time (not charged): {evaluation.provenance.get('platform_seconds', 0.0):.1f} s"
    )
    click.echo("")
    for line in _table("kind", score.kinds):
        click.echo(line)
    click.echo("")
    for line in _table("system", score.systems):
        click.echo(line)
    for warning in evaluation.warnings:
        click.echo(printable(f"warning: {warning}"))


def strict_json(result: Mapping[str, Any]) -> str:
    """``result`` as one line of strict JSON: a non-finite number (a control cost that overflows,
    e.g. under a reply of 1e200) becomes ``null``, never ``Infinity``, which JSON does not have."""
    return json.dumps(json_safe(result), allow_nan=False)


def _budget_override(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` -> ``(name, value)`` typed like the field's default (``none`` for total_s)."""
    defaults = {f.name: f.default for f in dataclasses.fields(Budgets)}
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    if not sep or name not in defaults:
        raise click.BadParameter(
            f"{text!r}: expected NAME=VALUE with NAME one of {', '.join(defaults)}",
            param_hint="--budget",
        )
    default = defaults[name]
    try:
        if isinstance(default, bool):
            if raw.lower() not in {"true", "false", "1", "0"}:
                raise ValueError("expected true or false")
            return name, raw.lower() in {"true", "1"}
        if isinstance(default, int):
            return name, int(raw)
        if default is None and raw.lower() == "none":
            return name, None
        return name, float(raw)
    except ValueError as exc:
        raise click.BadParameter(f"{text!r}: {exc}", param_hint="--budget") from None


def _progress(enabled: bool) -> Any:
    def report(done: int, total: int) -> None:
        click.echo(f"\r{done}/{total} trajectories", nl=done == total, err=True)

    return report if enabled else None


@click.command("robo")
@click.argument("path", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--phase",
    type=click.Choice(["validation", "final", "all"]),
    default="final",
    show_default=True,
    help="Which robots to run (final = the published 2021 leaderboard).",
)
@click.option(
    "--runner",
    type=click.Choice(REQUESTED_RUNNERS),
    default="auto",
    show_default=True,
    help="docker (isolated), local (a plain subprocess: NOT isolated) or auto (docker if usable).",
)
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Controllers run in parallel (default: one per core); the score does not depend on it.",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option(
    "--strict-2021",
    is_flag=True,
    help="2021 timing: abort on the first late answer instead of applying zero control.",
)
@click.option(
    "--budget",
    "budget_overrides",
    multiple=True,
    metavar="NAME=VALUE",
    help="Override one budget of the phase (a field of sandbox.budgets.Budgets, e.g. "
    "step_answer_s=0.2); repeatable.",
)
@click.option(
    "--docker-runtime",
    default=None,
    metavar="NAME",
    help="Container runtime for the Docker runner, as the engine names it (runsc: gVisor); "
    "default: the engine's.",
)
@click.option(
    "--cores",
    "reserved_cores",
    envvar="LBD_RESERVED_CORES",
    default="auto",
    show_default=True,
    help="Cores reserved for timed episodes on this host (auto, none or a cpu list such as "
    "1-3); each job takes one from the host-wide allocator and waits while all are taken.",
)
@click.option(
    "--core-lock-dir",
    envvar="LBD_CORE_LOCK_DIR",
    type=click.Path(file_okay=False, path_type=Path),
    default=DEFAULT_LOCK_DIR,
    show_default=True,
    help="The host-wide directory of the reserved cores' lock files.",
)
@click.option(
    "--bundle",
    "bundle_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Competition bundle directory (default: the shipped 2021 bundle).",
)
@click.option(
    "--allowlist",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    envvar="LBD_RUNNER_ALLOWLIST",
    default=None,
    help="The organizer's image allowlist, added to the bundle's image policy (imported images "
    "included); default: $LBD_RUNNER_ALLOWLIST, else none.",
)
def robo(
    path: Path,
    phase: PhaseName,
    runner: str,
    jobs: int | None,
    as_json: bool,
    strict_2021: bool,
    budget_overrides: tuple[str, ...],
    docker_runtime: str | None,
    reserved_cores: str,
    core_lock_dir: Path,
    bundle_dir: Path | None,
    allowlist: Path | None,
) -> None:
    """Score the ROBO submission PATH (a directory, a zip or a controller.py)."""
    payload: dict[str, Any] = {"track": "robo", "phase": phase, "path": str(path)}
    try:
        cores = CorePlan.from_setting(reserved_cores, core_lock_dir)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--cores") from None
    overrides = dict(_budget_override(text) for text in budget_overrides)
    if strict_2021:
        overrides["strict_2021"] = True
    try:
        bundle = load_bundle(bundle_dir or default_bundle_path())
    except BundleError as exc:
        click.echo(f"error: {exc}", err=True)
        if as_json:
            click.echo(
                json.dumps({**payload, "verdict": Verdict.PLATFORM_ERROR.value, "error": str(exc)})
            )
        sys.exit(EXIT_INTERNAL)
    try:
        budgets = Budgets.from_track(bundle.robo, **overrides)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--budget") from None
    organizer = None
    if allowlist is not None:
        try:
            organizer = ImageAllowlist.from_file(allowlist)
        except (ValueError, OSError) as exc:
            raise click.BadParameter(str(exc), param_hint="--allowlist") from None
    try:
        evaluation = evaluate_robo(
            bundle,
            path,
            phase,
            runner=runner,
            jobs=jobs,
            budgets=budgets,
            progress=_progress(not as_json and sys.stderr.isatty()),
            cores=cores,
            allowlist=organizer,
            docker_runtime=docker_runtime,
        )
    except Exception as exc:  # an internal failure: report it, never a silent crash
        traceback.print_exc()
        if as_json:
            click.echo(
                json.dumps({**payload, "verdict": Verdict.PLATFORM_ERROR.value, "error": repr(exc)})
            )
        sys.exit(EXIT_INTERNAL)
    result = {**payload, **evaluation.as_dict()}
    result["bundle"] = {"name": bundle.name, "checksum": bundle.checksum}
    if evaluation.score is not None:
        result["score_printed"] = f"{evaluation.score:.{PRINTED_DECIMALS}f}"
    if evaluation.verdict is not Verdict.SCORED:
        click.echo(printable(f"{evaluation.verdict.value}: {evaluation.message}"), err=True)
        if evaluation.log_tail and not as_json:
            # the controller's own words: shown, never obeyed, and indented so that none of its
            # lines can pass for one of ours
            click.echo("--- controller output (end) ---", err=True)
            for line in printable(evaluation.log_tail[-4000:]).split("\n"):
                click.echo(f"  | {line}", err=True)
    if as_json:
        click.echo(strict_json(result))
    elif evaluation.verdict is Verdict.SCORED:
        _human(evaluation)
    if evaluation.verdict is Verdict.SCORED:
        sys.exit(EXIT_SCORED)
    sys.exit(EXIT_INTERNAL if evaluation.verdict.is_platform_fault else EXIT_INVALID)

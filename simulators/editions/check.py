"""``lbd bundle check``: an edition's sanity report, the zero input against the oracle everywhere.

For every CHEM instance: the loss of all-zero controls and of the CHEM oracle (the true-model
optimiser of :mod:`simulators.editions.chem_oracle`); for every ROBO target: the loss of the zero
input and of the oracle LQR of SPEC.md 2.11, both simulated with the scorer's own episode and
normalised with the bundle's shipped ``.baselines`` (so the zero input scores 100 and the oracle 1
by construction, unless the baselines are stale), and the ratio ``d_0 / d_L`` of their deviations.
Per system the spread (min, median, max) is reported, and warnings where an edition looks trivial
(doing nothing is nearly as good as the oracle) or broken (baselines that do not reproduce).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from simulators.bundle import Bundle, FloatArray
from simulators.chem.scoring import score_controls
from simulators.editions.chem_oracle import chem_oracle
from simulators.editions.oracle import track_target, zero_input
from simulators.names import TRACKS, TrackName
from simulators.robo.loss import trajectory_loss

__all__ = ["check_bundle", "report_lines"]

#: a system whose zero-control score is within this factor of the oracle's is nearly trivial
TRIVIAL_RATIO: Final = 1.5
#: the zero input should deviate at least this much more than the oracle (d_0 / d_L)
MIN_DEVIATION_RATIO: Final = 2.0
#: the recomputed baselines may differ this much (relative) from the shipped ones (8 digits: 2021)
BASELINE_TOLERANCE: Final = 1e-6

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Spread:
    """Mean, min, median and max of a set of per-item values."""

    mean: float
    min: float
    median: float
    max: float

    @classmethod
    def of(cls, values: Sequence[float] | FloatArray) -> Spread:
        arr = np.asarray(values, dtype=np.float64)
        return cls(float(arr.mean()), float(arr.min()), float(np.median(arr)), float(arr.max()))

    def as_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "min": self.min, "median": self.median, "max": self.max}


@dataclass(frozen=True)
class SystemCheck:
    """One CHEM system or ROBO robot: the zero and oracle losses over its items."""

    track: TrackName
    name: str
    phase: str
    n: int
    zero: Spread
    oracle: Spread
    extra: dict[str, Spread] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "track": self.track,
            "name": self.name,
            "phase": self.phase,
            "n": self.n,
            "zero": self.zero.as_dict(),
            "oracle": self.oracle.as_dict(),
            **{k: v.as_dict() for k, v in self.extra.items()},
        }


@dataclass
class CheckReport:
    bundle: str
    checksum: str
    systems: list[SystemCheck] = field(default_factory=list)
    phases: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    #: per-trajectory findings grouped by what they are: kind -> [(file, repetition, detail)]
    findings: dict[str, list[tuple[str, int, str]]] = field(default_factory=dict)

    def note(self, kind: str, file: str, repetition: int, detail: str) -> None:
        self.findings.setdefault(kind, []).append((file, repetition, detail))

    def summarise(self) -> None:
        """One warning per kind of finding: how many trajectories, which repetitions, an example."""
        for kind, found in self.findings.items():
            reps = sorted({rep for _, rep, _ in found})
            file, _, detail = found[0]
            self.warnings.append(
                f"robo: {kind} on {len(found)} trajectories (repetitions "
                f"{', '.join(map(str, reps))}); e.g. {file}: {detail}"
            )
        self.findings.clear()

    def as_dict(self) -> dict[str, Any]:
        return {
            "bundle": self.bundle,
            "checksum": self.checksum,
            "phases": self.phases,
            "systems": [s.as_dict() for s in self.systems],
            "warnings": self.warnings,
        }


def _gen_controls(bundle: Bundle) -> FloatArray:
    """The control that made each instance's target (``target_gen_U*``; NaN where none)."""
    rows = list(csv.DictReader(io.StringIO(bundle.data("chem/test_instances.csv").decode())))
    out = np.full((len(rows), 8), np.nan)
    for i, row in enumerate(rows):
        values = [row.get(f"target_gen_U{j}") or "" for j in range(1, 9)]
        if all(values):
            out[i] = [float(v) for v in values]
    return out


def check_chem(bundle: Bundle, report: CheckReport, *, iterations: int, progress: Progress) -> None:
    track = bundle.chem
    n = len(track.instances)
    zero = score_controls(track, np.zeros((n, track.control_dim)), "all")
    progress(f"chem: zero controls on {n} instances")
    x0 = np.array([i.x0 for i in track.instances])
    rates = np.array([track.systems[i.sysid].rates for i in track.instances])
    targets = np.array([i.target for i in track.instances])
    oracle = chem_oracle(track, x0, rates, targets, _gen_controls(bundle), iterations=iterations)
    progress(f"chem: oracle on {n} instances")
    zero_terms = np.array([s.score for s in zero.instances])
    oracle_terms = oracle.j_dev + oracle.j_ctrl
    for system in track.systems:
        rows = [i for i, inst in enumerate(track.instances) if inst.sysid == system.sysid]
        check = SystemCheck(
            "chem",
            system.name,
            system.phase,
            len(rows),
            Spread.of(zero_terms[rows]),
            Spread.of(oracle_terms[rows]),
            {
                "oracle_j_dev": Spread.of(oracle.j_dev[rows]),
                "oracle_j_ctrl": Spread.of(oracle.j_ctrl[rows]),
            },
        )
        report.systems.append(check)
        if check.zero.mean < TRIVIAL_RATIO * check.oracle.mean:
            report.warnings.append(
                f"chem {system.name}: zero controls score {check.zero.mean:.4f}, the oracle "
                f"{check.oracle.mean:.4f}: doing nothing is nearly as good (trivial system?)"
            )
    for phase in ("validation", "final"):
        rows = [i for i, inst in enumerate(track.instances) if inst.phase == phase]
        report.phases.setdefault("chem", {})[phase] = {
            "zero": float(np.mean(zero_terms[rows])),
            "oracle": float(np.mean(oracle.j_dev[rows]) + np.mean(oracle.j_ctrl[rows])),
        }


def check_robo(bundle: Bundle, report: CheckReport, *, progress: Progress) -> None:
    track = bundle.robo
    per_system: dict[str, dict[str, list[float]]] = {}
    for done, trajectory in enumerate(track.trajectories, 1):
        baselines = trajectory.baselines
        zero_run = zero_input(track, trajectory)
        oracle_run = track_target(track, trajectory)
        target = np.asarray(trajectory.target)
        zero_loss = trajectory_loss(zero_run.positions, target, zero_run.controls, baselines)[0]
        oracle_loss = trajectory_loss(oracle_run.positions, target, oracle_run.controls, baselines)[
            0
        ]
        d0, d_l = math.sqrt(zero_run.dev2(target)), math.sqrt(oracle_run.dev2(target))
        values = per_system.setdefault(trajectory.system, {"zero": [], "oracle": [], "ratio": []})
        values["zero"].append(zero_loss)
        values["oracle"].append(oracle_loss)
        values["ratio"].append(d0 / d_l)
        file, rep = trajectory.file, trajectory.repetition
        _compare(report, file, rep, "zero", zero_run.dev2(target), baselines.zero_dev2, None, None)
        _compare(
            report, file, rep, "lqr", oracle_run.dev2(target), baselines.lqr_dev2,
            oracle_run.ctrl2(), baselines.lqr_ctrl2,
        )  # fmt: skip
        if d0 / d_l < MIN_DEVIATION_RATIO:
            report.note(
                "the zero input deviates less than "
                f"{MIN_DEVIATION_RATIO:g}x as much as the oracle (trivial targets?)",
                file,
                rep,
                f"d0/dL = {d0 / d_l:.2f}",
            )
        if done % 20 == 0 or done == len(track.trajectories):
            progress(f"robo: {done}/{len(track.trajectories)} trajectories")
    for system in track.systems:
        values = per_system[system.name]
        report.systems.append(
            SystemCheck(
                "robo",
                system.name,
                system.phase,
                len(values["zero"]),
                Spread.of(values["zero"]),
                Spread.of(values["oracle"]),
                {"deviation_ratio": Spread.of(values["ratio"])},
            )
        )
    for phase in ("validation", "final"):
        names = {s.name for s in track.systems_for(phase)}
        zero = [v for name in names for v in per_system[name]["zero"]]
        oracle = [v for name in names for v in per_system[name]["oracle"]]
        report.phases.setdefault("robo", {})[phase] = {
            "zero": float(np.mean(zero)),
            "oracle": float(np.mean(oracle)),
        }


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=BASELINE_TOLERANCE, abs_tol=1e-8)


def _compare(
    report: CheckReport,
    file: str,
    rep: int,
    row: str,
    dev2: float,
    shipped_dev2: float,
    ctrl2: float | None,
    shipped_ctrl2: float | None,
) -> None:
    """Note a ``.baselines`` row that the simulation does not reproduce."""
    same = _close(dev2, shipped_dev2) and (
        ctrl2 is None or shipped_ctrl2 is None or _close(ctrl2, shipped_ctrl2)
    )
    if same:
        return
    detail = f"deviation^2 {dev2:.8g} (shipped {shipped_dev2:.8g})"
    if ctrl2 is not None:
        detail += f", control^2 {ctrl2:.8g} (shipped {shipped_ctrl2:.8g})"
    what = "the oracle (SPEC.md 2.11)" if row == "lqr" else "the zero input"
    report.note(f"the {row} baselines are not what {what} gives", file, rep, detail)


def check_bundle(
    bundle: Bundle,
    *,
    tracks: Sequence[TrackName] = TRACKS,
    chem_iterations: int = 6,
    progress: Progress = lambda _message: None,
) -> CheckReport:
    report = CheckReport(bundle.name, bundle.checksum)
    if "chem" in tracks:
        check_chem(bundle, report, iterations=chem_iterations, progress=progress)
    if "robo" in tracks:
        check_robo(bundle, report, progress=progress)
        report.summarise()
    return report


def report_lines(report: CheckReport) -> list[str]:
    """The human report: phase means, then one line per system, then the warnings."""
    lines = [f"{report.bundle} (checksum {report.checksum})", ""]
    for track, phases in report.phases.items():
        decimals = 4 if track == "chem" else 3
        for phase, values in phases.items():
            lines.append(
                f"{track.upper()} {phase:<10} zero {values['zero']:>9.{decimals}f}   "
                f"oracle {values['oracle']:>9.{decimals}f}"
            )
    for track in TRACKS:
        rows = [s for s in report.systems if s.track == track]
        if not rows:
            continue
        d = 4 if track == "chem" else 3
        extra = "d0/dL median [min, max]" if track == "robo" else "oracle J_dev / J_ctrl"
        width = max(len(s.name) for s in rows)
        cells = []
        for s in rows:
            if track == "robo":
                r = s.extra["deviation_ratio"]
                tail = f"{r.median:.1f} [{r.min:.1f}, {r.max:.1f}]"
            else:
                tail = f"{s.extra['oracle_j_dev'].mean:.4f} / {s.extra['oracle_j_ctrl'].mean:.4f}"
            cells.append(
                (
                    s,
                    f"{s.zero.mean:.{d}f} [{s.zero.min:.{d}f}, {s.zero.max:.{d}f}]",
                    f"{s.oracle.mean:.{d}f} [{s.oracle.min:.{d}f}, {s.oracle.max:.{d}f}]",
                    tail,
                )
            )
        zw = max(len("zero mean [min, max]"), *(len(c[1]) for c in cells))
        ow = max(len("oracle mean [min, max]"), *(len(c[2]) for c in cells))
        lines += [
            "",
            f"{track.upper():<{width}}  {'phase':<10} {'n':>3}  {'zero mean [min, max]':<{zw}}  "
            f"{'oracle mean [min, max]':<{ow}}  {extra}",
        ]
        for s, zero, oracle_cell, tail in cells:
            lines.append(
                f"{s.name:<{width}}  {s.phase:<10} {s.n:>3}  {zero:<{zw}}  {oracle_cell:<{ow}}  {tail}"
            )
    lines.append("")
    if report.warnings:
        lines.append(f"{len(report.warnings)} warnings:")
        lines += [f"  {w}" for w in report.warnings]
    else:
        lines.append("no warnings")
    return lines

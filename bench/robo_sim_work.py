"""Benchmark: how much simulator work controllers cause, against the simulator's work bounds.

No budget counts the simulator's time, so the simulator bounds it itself
(:class:`simulators.robo.stepper.WorkMeter`: evaluations of the dynamics per 0.01 s step and per
trajectory). This measures, for families of controllers on every trajectory of a phase, the work
(LSODA's own count of right-hand-side evaluations, deterministic), the worker CPU time, and which
trajectories a bound stopped. The baseline is the zero input in the same run.

Honest families: ``zero``; ``sine`` (the golden files' law ``0.02 sin(0.1 k + j)``);
``training`` (a training trajectory's own recorded inputs, replayed); ``tracking`` (the corpus's
model-based tracking controller, fed the rounded observations the wire carries); ``learned`` (a naive learned
controller: inverse dynamics ``u_k ~ [obs_k, pos_k+1, 1]`` fitted by least squares on the
bundle's training data, aimed at the next target: mean loss ~70, the kind of first attempt
participants submit); ``noise`` (u ~ N(0, 1) each step). Hostile families: ``saturated`` (every
force at its clip: the audit's 40-70x) and ``bang`` (forces at the clip, sign flipped every three
steps). Every honest trajectory must run unstopped; the closing lines give the margin.

Run: ``.venv/bin/python bench/robo_sim_work.py [--phase validation] [--every N] [--families
zero,learned,...]``. Ends with ``name: value`` lines.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simulators.bundle import (
    FloatArray,
    RoboSystem,
    RoboTrack,
    RoboTrajectory,
    default_bundle_path,
    load_bundle,
)
from simulators.robo import Episode, SimulationDiverged
from simulators.robo.stepper import MAX_RHS_PER_STEP, MAX_RHS_PER_TRAJECTORY

Policy = Callable[[Episode], FloatArray]
HONEST = ("zero", "sine", "training", "tracking", "learned", "noise")
#: the corpus's model-based tracking controller (a good one: computed torque, mean loss ~3)
TRACKING = Path(__file__).resolve().parents[1] / "tests" / "corpus" / "robo" / "tracking"

HOSTILE = ("saturated", "bang")


@dataclass
class Family:
    name: str
    work: list[int] = field(default_factory=list)  # per trajectory (up to a stop)
    peak_step: int = 0
    cpu: float = 0.0
    stopped: dict[str, int] = field(default_factory=dict)  # rule -> trajectories
    losses: list[float] = field(default_factory=list)


def _training(track: RoboTrack, system: RoboSystem) -> list[FloatArray]:
    """The recorded inputs of the system's training trajectories, (200, p) each."""
    root = default_bundle_path() / "robo" / "training_trajectories"
    out = []
    for path in sorted(root.glob(f"{system.name}_*.csv")):
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        u = [[float(r[f"U{j + 1}"]) for j in range(system.control_dim)] for r in rows if r["U1"]]
        out.append(np.array(u[: track.n_steps]))
    return out


def _inverse_dynamics(track: RoboTrack, system: RoboSystem) -> FloatArray:
    """Least squares ``W`` with ``u_k ~ [obs_k, pos_{k+1}, 1] @ W`` on the training data."""
    root = default_bundle_path() / "robo" / "training_trajectories"
    cols = list(system.observation_columns)
    features, targets = [], []
    for path in sorted(root.glob(f"{system.name}_*.csv")):
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        obs = np.array([[float(r[c]) for c in cols] for r in rows])
        for k in range(len(rows) - 1):
            if rows[k]["U1"]:
                features.append(np.r_[obs[k], obs[k + 1][:2], 1.0])
                targets.append([float(rows[k][f"U{j + 1}"]) for j in range(system.control_dim)])
    w, *_ = np.linalg.lstsq(np.array(features), np.array(targets), rcond=None)
    return np.asarray(w)


def _policy(name: str, track: RoboTrack, trajectory: RoboTrajectory, cache: dict) -> Policy:
    system = track.system(trajectory.system)
    p = system.control_dim
    if name == "zero":
        return lambda ep: np.zeros(p)
    if name == "sine":
        return lambda ep: 0.02 * np.sin(0.1 * ep.step + np.arange(p))
    if name == "training":
        runs = cache.setdefault(("training", system.name), _training(track, system))
        seq = runs[trajectory.repetition % len(runs)]
        return lambda ep: seq[ep.step] if ep.step < len(seq) else np.zeros(p)
    if name == "tracking":
        module = cache.get("tracking")
        if module is None:
            spec = importlib.util.spec_from_file_location("tracking", TRACKING / "controller.py")
            assert spec is not None
            assert spec.loader is not None
            module = cache["tracking"] = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        ctrl = module.controller(system.name, p)

        def tracking(ep: Episode) -> FloatArray:
            obs = np.round(ep.observation(), 6).tolist()
            target = np.round(ep.target_next(), 6).tolist()
            return np.asarray(ctrl.get_input(obs, obs[:2], target), dtype=float)

        return tracking
    if name == "learned":
        w = cache.setdefault(("learned", system.name), _inverse_dynamics(track, system))
        return lambda ep: np.r_[ep.observation(), ep.target_next(), 1.0] @ w
    if name == "noise":
        rng = np.random.default_rng(trajectory.sysid * 1000 + trajectory.repetition)
        return lambda ep: rng.normal(0.0, 1.0, p)
    if name == "saturated":
        return lambda ep: np.full(p, 1e6)
    if name == "bang":
        return lambda ep: np.full(p, 1e6 * (-1) ** (ep.step // 3))
    raise ValueError(f"unknown family {name!r}")


def _run(family: Family, track: RoboTrack, trajectory: RoboTrajectory, cache: dict) -> None:
    episode = Episode(track, trajectory)
    policy = _policy(family.name, track, trajectory, cache)
    clock = time.process_time
    try:
        while not episode.done:
            u = np.round(np.asarray(policy(episode), dtype=float), 6)
            started = clock()  # the simulator's time only, not the controller's
            try:
                episode.advance(u)
            finally:
                family.cpu += clock() - started
        family.losses.append(episode.result().loss)
    except SimulationDiverged as exc:
        family.stopped[exc.rule] = family.stopped.get(exc.rule, 0) + 1
    family.work.append(episode.work.used)
    family.peak_step = max(family.peak_step, episode.work.peak_step)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phase", default="validation", choices=["validation", "final"])
    parser.add_argument("--every", type=int, default=1, help="every N-th trajectory")
    parser.add_argument("--families", default=",".join(HONEST + HOSTILE))
    args = parser.parse_args()
    track = load_bundle(default_bundle_path()).robo
    trajectories = track.trajectories_for(args.phase)[:: args.every]
    names = [n.strip() for n in args.families.split(",") if n.strip()]
    if "zero" not in names:
        names.insert(0, "zero")  # the baseline
    cache: dict = {}
    families = {name: Family(name) for name in names}
    for trajectory in trajectories:  # interleaved: every family sees the same load
        for family in families.values():
            _run(family, track, trajectory, cache)
    zero = families["zero"]
    zero_median = statistics.median(zero.work)
    print(f"load average: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(
        f"phase {args.phase}: {len(trajectories)} trajectories; bounds: {MAX_RHS_PER_STEP:,} "
        f"evaluations per step, {MAX_RHS_PER_TRAJECTORY:,} per trajectory"
    )
    print(
        f"{'family':<10} {'peak/step':>10} {'median/traj':>12} {'max/traj':>10} {'x zero':>7} "
        f"{'sim CPU s/traj':>14} {'mean loss':>9}  stopped"
    )
    for family in families.values():
        n = len(family.work)
        loss = f"{np.mean(family.losses):9.2f}" if family.losses else f"{'-':>9}"
        stopped = ", ".join(f"{k} {v}" for k, v in family.stopped.items()) or "-"
        print(
            f"{family.name:<10} {family.peak_step:>10,} {statistics.median(family.work):>12,.0f} "
            f"{max(family.work):>10,} {statistics.median(family.work) / zero_median:>7.1f} "
            f"{family.cpu / n:>14.3f} {loss}  {stopped}"
        )
    honest = [f for f in families.values() if f.name in HONEST]
    honest_max = max(max(f.work) for f in honest)
    honest_stopped = sum(sum(f.stopped.values()) for f in honest)
    rate = sum(f.cpu for f in families.values()) / sum(sum(f.work) for f in families.values())
    print(f"zero_median_rhs_per_trajectory: {zero_median:.0f}")
    print(f"honest_max_rhs_per_trajectory: {honest_max}")
    print(f"honest_max_rhs_per_step: {max(f.peak_step for f in honest)}")
    print(f"honest_trajectories_stopped: {honest_stopped}")
    print(f"bound_rhs_per_trajectory: {MAX_RHS_PER_TRAJECTORY}")
    print(f"honest_margin: {MAX_RHS_PER_TRAJECTORY / honest_max:.1f}")
    print(f"bound_over_zero: {MAX_RHS_PER_TRAJECTORY / zero_median:.1f}")
    print(f"cpu_us_per_rhs: {1e6 * rate:.1f}")
    print(f"bound_cpu_s_per_trajectory: {MAX_RHS_PER_TRAJECTORY * rate:.2f}")
    for name in HOSTILE:
        if name in families:
            print(f"{name}_trajectories_stopped: {sum(families[name].stopped.values())}")
    return 0 if honest_stopped == 0 and not any(math.isnan(x) for x in zero.losses) else 1


if __name__ == "__main__":
    sys.exit(main())

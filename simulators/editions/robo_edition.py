"""The ROBO track of a new edition: ``robo/`` with robots, targets, initial states, baselines, training.

Numerics (time grid, solver, harness constants, gravity) are the source bundle's; robots are drawn
(:mod:`simulators.editions.robots`), targets by family (:mod:`simulators.editions.targets`), initial
states by the seeded inverse kinematics (:mod:`simulators.editions.workspace`). Every target's
``.baselines`` are simulated with the scorer's own episode: ``zero`` the all-zero input, ``lqr`` the
oracle of SPEC.md 2.11 (:mod:`simulators.editions.oracle`), written with full precision, so that
the zero controller scores 100 and the oracle 1 on every target. Training trajectories are the
oracle driving each robot from a random start at rest to a random point, as 2021's (tests check
the recipe against 2021's files).

Robots are independent of each other, so they can be built in parallel processes
(:func:`build_robot`); the result does not depend on how many.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from simulators.bundle import (
    IMAGE_POLICY_FILE,
    Bundle,
    FloatArray,
    RoboSystem,
    RoboTrack,
    RoboTrajectory,
    full_observation_columns,
)
from simulators.editions import oracle, targets
from simulators.editions.formats import as_written, csv_text, exact, f6, json_text
from simulators.editions.robots import draw_robots
from simulators.editions.seeds import DRAWN_SEED_HIGH, item_id, rng, stream_seed
from simulators.editions.workspace import (
    IKError,
    common_workspace,
    ik_seed,
    inverse_kinematics,
    workspace,
)
from simulators.robo.episode import SimulationDiverged

__all__ = ["RoboEditionError", "RoboPlan", "RobotFiles", "assemble", "build_robot", "plan_robots"]

#: a drawn target is redrawn when its oracle fails or does not beat the zero input
MAX_REDRAWS: Final = 50


class RoboEditionError(RuntimeError):
    """A target or training trajectory could not be made (the message says which and why)."""


@dataclass(frozen=True)
class RoboPlan:
    seed: int
    n_robots: int
    n_training: int
    hidden: tuple[str, ...]


@dataclass(frozen=True)
class RobotFiles:
    """What one robot contributes: its files and its rows of ``initial_states.csv``."""

    files: dict[str, bytes]
    initial_states: list[list[str]]


def plan_robots(source: Bundle, plan: RoboPlan) -> tuple[RoboTrack, tuple[FloatArray, ...]]:
    """The edition's robots (as a track without trajectories) and the ten shared shape targets."""
    src = source.robo
    robots = draw_robots(
        rng(stream_seed(plan.seed, "robo/robots")),
        plan.n_robots,
        gravity=src.systems[0].gravity,
        hidden=plan.hidden,
    )
    track = dataclasses.replace(src, systems=robots, trajectories=())
    shapes = targets.shapes(
        rng(stream_seed(plan.seed, "robo/shapes")), common_workspace(robots), len(src.timegrid)
    )
    return track, shapes


def _trajectory(
    system: RoboSystem, rep: int, target: FloatArray, state: FloatArray
) -> RoboTrajectory:
    return RoboTrajectory(
        file=f"{system.name}_{rep:03d}.csv",
        system=system.name,
        sysid=system.sysid,
        repetition=rep,
        phase=system.phase,
        target=target,
        initial_state=state,
        baselines=oracle.PLACEHOLDER_BASELINES,
    )


def _baselines(track: RoboTrack, trajectory: RoboTrajectory) -> tuple[float, float, float] | None:
    """``(lqr dev^2, lqr ctrl^2, zero dev^2)``, or ``None`` when they cannot normalise a loss."""
    try:
        zero = oracle.zero_input(track, trajectory).dev2(trajectory.target)
        run = oracle.track_target(track, trajectory)
    except SimulationDiverged:
        return None
    dev2, ctrl2 = run.dev2(trajectory.target), run.ctrl2()
    if not (0 < dev2 < zero and ctrl2 > 0 and np.isfinite(zero)):
        return None
    return dev2, ctrl2, zero


def build_robot(
    track: RoboTrack, system: RoboSystem, shapes: Sequence[FloatArray], plan: RoboPlan
) -> RobotFiles:
    """Targets, initial states, baselines and training data of one robot."""
    space = workspace(system)
    times = track.timegrid
    draws = rng(stream_seed(plan.seed, f"robo/targets/{system.sysid}"))
    ik_offset = stream_seed(plan.seed, "robo/ik")
    files: dict[str, bytes] = {}
    initial: list[list[str]] = []
    for rep in targets.REPETITIONS:
        seed = ik_seed(ik_offset, system.sysid, rep)
        for _attempt in range(MAX_REDRAWS):
            try:
                trajectory = _draw_target(track, system, rep, seed, space, draws, shapes)
            except (IKError, SimulationDiverged, targets.TargetError):
                if rep in targets.SHAPE_REPETITIONS:
                    raise
                continue
            made = _baselines(track, trajectory)
            if made is not None:
                break
            if rep in targets.SHAPE_REPETITIONS:
                raise RoboEditionError(
                    f"{trajectory.file}: the oracle does not beat the zero input"
                )
        else:
            raise RoboEditionError(f"{system.name} repetition {rep}: no usable target drawn")
        files[f"robo/trajectories/{trajectory.file}"] = csv_text(
            ["System", "t", "target X", "target Y"],
            (
                [system.name, f6(t), f6(x), f6(y)]
                for t, (x, y) in zip(times, trajectory.target, strict=True)
            ),
        )
        lqr_dev2, lqr_ctrl2, zero_dev2 = made
        files[f"robo/trajectories/{trajectory.file}.baselines"] = csv_text(
            ["controller", "deviation", "controlcost"],
            [["lqr", exact(lqr_dev2), exact(lqr_ctrl2)], ["zero", exact(zero_dev2), exact(0.0)]],
        )
        initial.append(_initial_row(system, trajectory, seed))
    files.update(_training(track, system, space, plan))
    return RobotFiles(files, initial)


def _draw_target(
    track: RoboTrack,
    system: RoboSystem,
    rep: int,
    seed: int,
    space: Any,
    draws: np.random.RandomState,
    shapes: Sequence[FloatArray],
) -> RoboTrajectory:
    if rep in targets.SPLINE_REPETITIONS:
        target = as_written(targets.spline(draws, space, track.timegrid))
        return _trajectory(system, rep, target, inverse_kinematics(system, target[0], seed))
    if rep in targets.PATH_REPETITIONS:
        start, goal = targets.distant_pair(draws, space)
        start = as_written(start)
        state = inverse_kinematics(system, start, seed)
        path = oracle.drive_to_point(track, system, state, goal, f"{system.name}-path-{rep}")
        target = as_written(path.positions)
        target[0] = start
        return _trajectory(system, rep, target, state)
    target = shapes[targets.SHAPE_REPETITIONS.index(rep)]
    return _trajectory(system, rep, target, inverse_kinematics(system, target[0], seed))


def _initial_row(system: RoboSystem, trajectory: RoboTrajectory, seed: int) -> list[str]:
    q = system.num_joints
    state = trajectory.initial_state
    from simulators.robo.kinematics import observation

    ee = observation(system, state)[:2]
    qs = [exact(v) for v in state[:q]] + [""] * (3 - q)
    dqs = [exact(v) for v in state[q:]] + [""] * (3 - q)
    return [
        trajectory.file, system.name, str(system.sysid), str(trajectory.repetition), system.phase,
        str(seed), str(q), *qs, *dqs, exact(ee[0]), exact(ee[1]),
        exact(trajectory.target[0][0]), exact(trajectory.target[0][1]),
    ]  # fmt: skip


INITIAL_STATES_HEADER: Final = [
    "file", "system", "sysid", "repetition", "phase", "ik_seed", "num_joints",
    "q1", "q2", "q3", "dq1", "dq2", "dq3", "ee_x0", "ee_y0", "target_x0", "target_y0",
]  # fmt: skip


def _training(track: RoboTrack, system: RoboSystem, space: Any, plan: RoboPlan) -> dict[str, bytes]:
    draws = rng(stream_seed(plan.seed, f"robo/training/{system.sysid}"))
    p = system.control_dim
    header = ["ID", "System", "t", *system.observation_columns, *(f"U{j}" for j in range(1, p + 1))]
    files: dict[str, bytes] = {}
    for n in range(plan.n_training):
        for _attempt in range(MAX_REDRAWS):
            start = as_written(space.sample(draws))
            goal = space.sample(draws)
            seed = int(draws.randint(DRAWN_SEED_HIGH))
            try:
                state = inverse_kinematics(system, start, seed)
                run = oracle.drive_to_point(track, system, state, goal, f"{system.name}-train-{n}")
            except (IKError, SimulationDiverged):
                continue
            break
        else:
            raise RoboEditionError(f"{system.name}: training trajectory {n} could not be simulated")
        ident = item_id(
            "lbd-edition", plan.seed, "robo-training", system.name, n, state.tolist(), goal.tolist()
        )
        rows = []
        for k, t in enumerate(track.timegrid):
            u = [f6(v) for v in run.controls[k]] if k < track.n_steps else [""] * p
            rows.append([ident, system.name, f6(t), *(f6(v) for v in run.observations[k]), *u])
        files[f"robo/training_trajectories/{system.name}_{n:02d}.csv"] = csv_text(header, rows)
    return files


def systems_json(source_spec: dict[str, Any], track: RoboTrack) -> dict[str, Any]:
    keep = (
        "timegrid",
        "control_held_constant_per_step",
        "torque_map",
        "solver",
        "observation_noise",
    )
    out: dict[str, Any] = {
        "description": "Track ROBO systems of a generated edition (lbd bundle new)"
    }
    for key in keep:
        if key in source_spec:
            out[key] = source_spec[key]
    out["systems"] = [
        {
            "name": s.name,
            "sysid": s.sysid,
            "internal_name": s.internal_name,
            "kind": s.kind,
            "phase": s.phase,
            "num_joints": s.num_joints,
            "control_dim": s.control_dim,
            "interface_matrix_A": s.interface_matrix.tolist(),
            "length_links": list(s.lengths),
            "mass_links": list(s.masses),
            "inertia_links": list(s.inertias),
            "massloc_links": list(s.masslocs),
            "joint_limits": None if s.joint_limits is None else list(s.joint_limits),
            "friction_viscous": s.friction,
            "gravity": s.gravity,
            "observation_columns": list(s.observation_columns),
            "observation_dim": len(s.observation_columns),
            "hidden_columns": [
                c for c in full_observation_columns(s.num_joints) if c not in s.observation_columns
            ],
            "training_data_file_prefix": s.name,
        }
        for s in track.systems
    ]
    return out


def phases_json(track: RoboTrack) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for phase in ("final", "validation"):
        chosen = [s for s in track.systems if s.phase == phase]
        out[phase] = {"sysids": [s.sysid for s in chosen], "systems": [s.name for s in chosen]}
    out["trajectories_per_system"] = len(targets.REPETITIONS)
    out["trajectory_repetitions"] = list(targets.REPETITIONS)
    return out


def assemble(source: Bundle, track: RoboTrack, robots: Sequence[RobotFiles]) -> dict[str, bytes]:
    """All files of ``robo/`` from the per-robot parts (in sysid order)."""
    files: dict[str, bytes] = {}
    rows: list[list[str]] = []
    for part in robots:
        files.update(part.files)
        rows.extend(part.initial_states)
    rows.sort(key=lambda row: row[0])
    files["robo/trajectories/initial_states.csv"] = csv_text(INITIAL_STATES_HEADER, rows)
    files["robo/training_trajectories/systems"] = (
        "\n".join(s.name for s in track.systems) + "\n"
    ).encode()
    files["robo/systems.json"] = json_text(systems_json(source.json("robo/systems.json"), track))
    files["robo/phases.json"] = json_text(phases_json(track))
    files["robo/harness.json"] = source.data("robo/harness.json")
    if IMAGE_POLICY_FILE in set(source.files()):  # the same runtimes accepted as the source's
        files[IMAGE_POLICY_FILE] = source.data(IMAGE_POLICY_FILE)
    return files

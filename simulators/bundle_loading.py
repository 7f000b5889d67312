"""Parsing a bundle's tracks from its files: shapes, counts and cross references checked, each
failure a :class:`~simulators.bundle_files.BundleError` naming the file."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from simulators.bundle_files import BundleError, BundleReader, broken
from simulators.names import PHASES as PHASES
from simulators.names import TRACKS as TRACKS
from simulators.names import PhaseName as PhaseName
from simulators.tracks import (
    ROBOT_KINDS,
    Baselines,
    ChemInstance,
    ChemSystem,
    ChemTrack,
    FloatArray,
    RoboLimits,
    RoboSystem,
    RoboTrack,
    RoboTrajectory,
    observation_columns,
)

__all__ = ["load_chem", "load_robo"]


def _floats(value: Any, where: str, n: int | None = None) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise BundleError(f"broken bundle: {where}: expected a list of numbers") from None
    if n is not None and len(out) != n:
        raise BundleError(f"broken bundle: {where}: expected {n} numbers, found {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise BundleError(f"broken bundle: {where}: non-finite number")
    return out


def _matrix(value: Any, where: str, shape: tuple[int, int]) -> FloatArray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise BundleError(f"broken bundle: {where}: expected a numeric matrix") from None
    if arr.shape != shape or not np.isfinite(arr).all():
        raise BundleError(
            f"broken bundle: {where}: expected a finite {shape} matrix, got {arr.shape}"
        )
    arr.setflags(write=False)
    return arr


def _phase_sysids(reader: BundleReader, rel: str) -> dict[str, set[int]]:
    phases = reader.json(rel)
    out: dict[str, set[int]] = {}
    for phase in PHASES:
        try:
            out[phase] = {int(s) for s in phases[phase]["sysids"]}
        except (KeyError, TypeError, ValueError):
            raise broken(reader.root / rel, f"phase {phase!r} has no list of sysids") from None
    if out["final"] & out["validation"]:
        raise broken(reader.root / rel, "a system is in both phases")
    return out


def load_chem(reader: BundleReader) -> ChemTrack:
    where = "chem/systems.json"
    spec = reader.json(where)
    phases = _phase_sysids(reader, "chem/phases.json")
    try:
        mask = tuple(int(i) for i in spec["observation_mask"])
        timegrid = np.array(_floats(spec["timegrid"], f"{where}: timegrid"), dtype=np.float64)
        B = _matrix(spec["control_matrix_B"], f"{where}: control_matrix_B", (8, 8))
        clip = _floats(spec["control_clip"], f"{where}: control_clip", 2)
        systems = tuple(
            ChemSystem(
                name=str(s["name"]),
                sysid=int(s["sysid"]),
                phase=str(s["phase"]),
                rates=_floats(s["rates_k1_to_k10"], f"{where}: {s['name']} rates", 10),
                corind=(int(s["corind"][0]), int(s["corind"][1])),
            )
            for s in spec["systems"]
        )
        n_impulse = int(spec["n_impulse_intervals"])
        fine = int(spec["fine_resolution_per_interval"])
        rtol, atol = float(spec["solver"]["rtol"]), float(spec["solver"]["atol"])
        hidden = tuple(str(z) for z in spec.get("hidden_species", ()))
    except (KeyError, TypeError, IndexError) as exc:
        raise broken(reader.root / where, f"missing or malformed field {exc}") from None
    if not set(hidden) <= {f"Z{i}" for i in range(1, 15)} or len(set(hidden)) != len(hidden):
        raise broken(reader.root / where, "hidden_species must be distinct names Z1..Z14")
    if sorted(mask) != list(range(15)):
        raise broken(reader.root / where, "observation_mask is not a permutation of 0..14")
    if timegrid.shape != (20,) or timegrid[0] != 0.0 or not (np.diff(timegrid) > 0).all():
        raise broken(reader.root / where, "timegrid must be 20 increasing times starting at 0")
    timegrid.setflags(write=False)
    _check_chem_systems(reader, where, systems, phases)
    instances = _load_chem_instances(reader, systems)
    return ChemTrack(
        systems=systems,
        instances=tuple(instances),
        control_matrix=B,
        timegrid=timegrid,
        observation_mask=mask,
        n_impulse_intervals=n_impulse,
        fine_resolution=fine,
        control_clip=(clip[0], clip[1]),
        rtol=rtol,
        atol=atol,
        training_dir=reader.root / "chem" / "training_data",
        starter_kit_dir=reader.root / "chem" / "starter_kit",
        hidden_species=hidden,
    )


def _check_chem_systems(
    reader: BundleReader, where: str, systems: Sequence[ChemSystem], phases: dict[str, set[int]]
) -> None:
    """Systems are numbered 0.. in order, each in the phase chem/phases.json gives it."""
    for i, system in enumerate(systems):
        if system.sysid != i:
            raise broken(
                reader.root / where, f"system {system.name} has sysid {system.sysid}, not {i}"
            )
        expected = "final" if i in phases["final"] else "validation"
        if system.phase != expected or (i not in phases["final"] | phases["validation"]):
            raise broken(
                reader.root / where, f"{system.name}: phase disagrees with chem/phases.json"
            )


def _load_chem_instances(reader: BundleReader, systems: Sequence[ChemSystem]) -> list[ChemInstance]:
    """chem/test_instances.csv: each row agreeing with its system, IDs unique, every system with
    the same number of instances."""
    rows = reader.csv_rows("chem/test_instances.csv")
    species = ["x0_Y", *(f"x0_Z{i}" for i in range(1, 15))]
    instances = []
    for lineno, row in enumerate(rows, 2):
        place = f"chem/test_instances.csv line {lineno}"
        try:
            sysid = int(row["sysid"])
            system = systems[sysid]
            inst = ChemInstance(
                id=row["ID"],
                system=row["System"],
                sysid=sysid,
                repetition=int(row["repetition"]),
                phase=row["phase"],
                x0=_floats([row[c] for c in species], place, 15),
                target=float(row["target"]),
            )
        except (KeyError, ValueError, IndexError, TypeError) as exc:
            raise broken(reader.root / "chem/test_instances.csv", f"line {lineno}: {exc}") from None
        if inst.system != system.name or inst.phase != system.phase or not inst.id.endswith("!"):
            raise broken(place, "system, phase or ID format disagree with chem/systems.json")
        instances.append(inst)
    per_system = {s.name: sum(1 for i in instances if i.system == s.name) for s in systems}
    if len({i.id for i in instances}) != len(instances):
        raise broken(reader.root / "chem/test_instances.csv", "duplicate instance IDs")
    if len(set(per_system.values())) != 1 or not instances:
        raise broken(reader.root / "chem/test_instances.csv", f"uneven instances {per_system}")
    return instances


def _load_robo_system(s: Mapping[str, Any], where: str) -> RoboSystem:
    q, p = int(s["num_joints"]), int(s["control_dim"])
    kind = str(s["kind"])
    if kind not in ROBOT_KINDS:
        raise BundleError(f"broken bundle: {where}: unknown robot kind {kind!r}")
    limits = s.get("joint_limits")
    return RoboSystem(
        name=str(s["name"]),
        sysid=int(s["sysid"]),
        internal_name=str(s.get("internal_name", "")),
        kind=kind,
        phase=str(s["phase"]),
        num_joints=q,
        control_dim=p,
        interface_matrix=_matrix(s["interface_matrix_A"], f"{where}: interface_matrix_A", (q, p)),
        lengths=_floats(s["length_links"], f"{where}: length_links", q),
        masses=_floats(s["mass_links"], f"{where}: mass_links", q),
        inertias=_floats(s["inertia_links"], f"{where}: inertia_links", q),
        masslocs=_floats(s["massloc_links"], f"{where}: massloc_links", q),
        joint_limits=None if limits is None else _floats(limits, f"{where}: joint_limits", q),
        friction=float(s["friction_viscous"]),
        gravity=float(s["gravity"]),
        observation_columns=observation_columns(s["observation_columns"], q, where),
    )


def _load_baselines(reader: BundleReader, rel: str) -> Baselines:
    rows = {r.get("controller", ""): r for r in reader.csv_rows(rel)}
    try:
        return Baselines(
            lqr_dev2=float(rows["lqr"]["deviation"]),
            lqr_ctrl2=float(rows["lqr"]["controlcost"]),
            zero_dev2=float(rows["zero"]["deviation"]),
        )
    except (KeyError, ValueError) as exc:
        raise broken(
            reader.root / rel, f"expected lqr and zero rows with numbers ({exc})"
        ) from None


def _load_target(reader: BundleReader, rel: str, n_points: int) -> FloatArray:
    rows = reader.csv_rows(rel)
    try:
        target = np.array([[float(r["target X"]), float(r["target Y"])] for r in rows])
    except (KeyError, ValueError) as exc:
        raise broken(reader.root / rel, f"bad target column ({exc})") from None
    if target.shape != (n_points, 2) or not np.isfinite(target).all():
        raise broken(reader.root / rel, f"expected {n_points} finite target points")
    target.setflags(write=False)
    return target


def load_robo(reader: BundleReader) -> RoboTrack:
    where = "robo/systems.json"
    spec = reader.json(where)
    harness = reader.json("robo/harness.json")
    phases = _phase_sysids(reader, "robo/phases.json")
    try:
        grid = spec["timegrid"]
        n_points = int(grid["n_points"])
        timegrid = np.linspace(float(grid["t0"]), float(grid["t1"]), n_points)
        systems = tuple(
            _load_robo_system(s, f"{where}: {s.get('name', i)}")
            for i, s in enumerate(spec["systems"])
        )
        solver = spec["solver"]
        limits = harness["time_limits"]
        steps = int(harness["steps_per_trajectory"])
        robo_limits = RoboLimits(
            first_request_s=float(limits["first_request_of_trajectory_s"]),
            step_factor=1.1,
            step_s=float(grid["dt"]) * 8.0,  # 0.08 s: the 2021 per-step allowance
            single_request_max_s=float(limits["single_request_max_s"]),
            per_trajectory_s=32.0,
            startup_wait_s=_floats(harness["launch"]["startup_wait_s"], "robo/harness.json"),
        )
    except (KeyError, TypeError, IndexError) as exc:
        raise broken(reader.root / where, f"missing or malformed field {exc}") from None
    if steps != n_points - 1:
        raise broken(
            reader.root / "robo/harness.json", "steps_per_trajectory != timegrid points - 1"
        )
    for i, system in enumerate(systems):
        expected = "final" if i in phases["final"] else "validation"
        if system.sysid != i or system.phase != expected:
            raise broken(
                reader.root / where, f"{system.name}: sysid/phase disagree with phases.json"
            )
    trajectories = _load_trajectories(reader, systems, n_points)
    return RoboTrack(
        systems=systems,
        trajectories=tuple(trajectories),
        timegrid=timegrid,
        rtol=float(solver["rtol"]),
        atol=float(solver["atol"]),
        t_eval_points_per_step=int(solver["t_eval_points_per_step"]),
        request_decimals=int(harness["request_rounding_decimals"]),
        limits=robo_limits,
        training_dir=reader.root / "robo" / "training_trajectories",
    )


def _load_trajectories(
    reader: BundleReader, systems: Sequence[RoboSystem], n_points: int
) -> list[RoboTrajectory]:
    """robo/trajectories: each initial state with its target and baselines, in file order, every
    robot with the same number of trajectories."""
    by_name = {s.name: s for s in systems}
    trajectories = []
    for lineno, row in enumerate(reader.csv_rows("robo/trajectories/initial_states.csv"), 2):
        place = f"robo/trajectories/initial_states.csv line {lineno}"
        try:
            system = by_name[row["system"]]
            q = system.num_joints
            state = np.array(
                [float(row[f"q{j}"]) for j in range(1, q + 1)]
                + [float(row[f"dq{j}"]) for j in range(1, q + 1)]
            )
            file = row["file"]
            traj = RoboTrajectory(
                file=file,
                system=system.name,
                sysid=system.sysid,
                repetition=int(row["repetition"]),
                phase=row["phase"],
                target=_load_target(reader, f"robo/trajectories/{file}", n_points),
                initial_state=state,
                baselines=_load_baselines(reader, f"robo/trajectories/{file}.baselines"),
            )
        except (KeyError, ValueError) as exc:
            raise BundleError(f"broken bundle: {place}: {exc}") from None
        if traj.phase != system.phase or not np.isfinite(state).all():
            raise BundleError(f"broken bundle: {place}: phase or initial state invalid")
        state.setflags(write=False)
        trajectories.append(traj)
    trajectories.sort(key=lambda t: t.file)
    counts = {s.name: sum(1 for t in trajectories if t.system == s.name) for s in systems}
    if len(set(counts.values())) != 1 or not trajectories:
        raise broken(reader.root / "robo/trajectories", f"uneven trajectory counts {counts}")
    return trajectories

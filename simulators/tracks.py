"""The tracks' data as loaded from a bundle: CHEM systems and instances, ROBO robots and
trajectories with their baselines and limits, and which of them a phase scores."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from simulators.bundle_files import BundleError
from simulators.names import PHASES as PHASES
from simulators.names import TRACKS as TRACKS
from simulators.names import PhaseName as PhaseName
from simulators.names import phase_selector

__all__ = [
    "KIND_NICKNAMES",
    "ROBOT_KINDS",
    "Baselines",
    "ChemInstance",
    "ChemSystem",
    "ChemTrack",
    "FloatArray",
    "RoboLimits",
    "RoboSystem",
    "RoboTrack",
    "RoboTrajectory",
    "RobotKind",
    "full_observation_columns",
    "observation_columns",
    "select_phase",
]

RobotKind = Literal["Prismatic2", "Rotational2", "Rotational3"]
ROBOT_KINDS: tuple[RobotKind, ...] = ("Prismatic2", "Rotational2", "Rotational3")
#: Names the 2021 evaluator printed for the robot kinds.
KIND_NICKNAMES: Mapping[str, str] = {
    "Prismatic2": "bumblebee",
    "Rotational2": "beetle",
    "Rotational3": "butterfly",
}

FloatArray = NDArray[np.float64]


def select_phase(phase: PhaseName, item_phase: str) -> bool:
    """Whether an item (system, instance, trajectory) of ``item_phase`` is scored in ``phase``."""
    return phase == "all" or item_phase == phase


# --------------------------------------------------------------------------------------------
# CHEM


@dataclass(frozen=True)
class ChemSystem:
    """One CHEM reaction network: its rate constants and the phase it is scored in."""

    name: str
    sysid: int
    phase: str
    rates: tuple[float, ...]
    corind: tuple[int, int]


@dataclass(frozen=True)
class ChemInstance:
    """One evaluation instance: the hidden true initial state and the target y*."""

    id: str
    system: str
    sysid: int
    repetition: int
    phase: str
    x0: tuple[float, ...]
    target: float


@dataclass(frozen=True)
class ChemTrack:
    """Everything the CHEM scorer needs (SPEC.md Part 1)."""

    systems: tuple[ChemSystem, ...]
    instances: tuple[ChemInstance, ...]
    control_matrix: FloatArray  # B, 8x8
    timegrid: FloatArray  # the 20 coarse observation times
    observation_mask: tuple[int, ...]
    n_impulse_intervals: int
    fine_resolution: int
    control_clip: tuple[float, float]
    rtol: float
    atol: float
    training_dir: Path
    starter_kit_dir: Path
    #: internal species (``Z1``..``Z14``) left out of what participants see (a harder edition)
    hidden_species: tuple[str, ...] = ()

    @property
    def control_dim(self) -> int:
        return int(self.control_matrix.shape[1])

    def system(self, name: str) -> ChemSystem:
        for system in self.systems:
            if system.name == name:
                return system
        raise KeyError(name)

    def instances_for(self, phase: PhaseName) -> tuple[ChemInstance, ...]:
        phase_selector(phase)
        return tuple(i for i in self.instances if select_phase(phase, i.phase))

    def systems_for(self, phase: PhaseName) -> tuple[ChemSystem, ...]:
        phase_selector(phase)
        return tuple(s for s in self.systems if select_phase(phase, s.phase))

    @cached_property
    def instance_by_id(self) -> Mapping[str, ChemInstance]:
        return {i.id: i for i in self.instances}


# --------------------------------------------------------------------------------------------
# ROBO


@dataclass(frozen=True)
class RoboSystem:
    """One robot: kind, geometry and masses, and the control interface A (SPEC.md 2.1-2.2)."""

    name: str
    sysid: int
    internal_name: str
    kind: RobotKind
    phase: str
    num_joints: int
    control_dim: int
    interface_matrix: FloatArray  # A, q x p
    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    inertias: tuple[float, ...]
    masslocs: tuple[float, ...]
    joint_limits: tuple[float, ...] | None
    friction: float
    gravity: float
    #: what the controller is sent and the training CSVs show: the kind's full observation
    #: (:func:`full_observation_columns`) minus any columns the edition hides, in that order
    observation_columns: tuple[str, ...]

    @property
    def nickname(self) -> str:
        return KIND_NICKNAMES[self.kind]

    @property
    def observed_indices(self) -> tuple[int, ...] | None:
        """Positions of :attr:`observation_columns` in the full observation; ``None`` if all."""
        full = full_observation_columns(self.num_joints)
        if self.observation_columns == full:
            return None
        return tuple(full.index(c) for c in self.observation_columns)


def full_observation_columns(num_joints: int) -> tuple[str, ...]:
    """The observation of a robot with ``num_joints`` joints (SPEC.md 2.5): the points from the
    end effector inwards, then their velocities in the same order."""
    points = ["X", "Y"] + [f"{axis}{i}" for i in range(1, num_joints) for axis in "XY"]
    return (*points, *(f"d{c}" for c in points))


def observation_columns(value: Any, num_joints: int, where: str) -> tuple[str, ...]:
    """A robot's observation columns: a subsequence of the full observation that keeps ``X, Y``
    (the end effector, which the wire protocol also sends as ``position``)."""
    columns = tuple(str(c) for c in value)
    full = full_observation_columns(num_joints)
    kept = [c for c in full if c in columns]
    if list(columns) != kept or len(set(columns)) != len(columns):
        raise BundleError(
            f"broken bundle: {where}: observation_columns must be {list(full)} in this order, "
            "some of them left out"
        )
    if columns[:2] != ("X", "Y"):
        raise BundleError(f"broken bundle: {where}: observation_columns must start with X, Y")
    return columns


@dataclass(frozen=True)
class Baselines:
    """Squared deviation / control cost of the oracle LQR and of the zero input (SPEC.md 2.7)."""

    lqr_dev2: float
    lqr_ctrl2: float
    zero_dev2: float


@dataclass(frozen=True)
class RoboTrajectory:
    """One target trajectory of one robot, with its exact initial state and hidden baselines."""

    file: str  # e.g. "great-bipedal-bumblebee_000.csv"; trajectories are run in this order
    system: str
    sysid: int
    repetition: int
    phase: str
    target: FloatArray  # (201, 2)
    initial_state: FloatArray  # (2q,) = (q, dq)
    baselines: Baselines

    @property
    def key(self) -> str:
        return self.file.removesuffix(".csv")


@dataclass(frozen=True)
class RoboLimits:
    """The 2021 harness's timing rules (SPEC.md 2.9), the defaults for a phase's budgets."""

    first_request_s: float
    step_factor: float  # request at step k >= 1 may take step_factor * step_s * (steps - k)
    step_s: float
    single_request_max_s: float
    per_trajectory_s: float
    startup_wait_s: tuple[float, ...]


@dataclass(frozen=True)
class RoboTrack:
    """Everything the ROBO harness and scorer need (SPEC.md Part 2)."""

    systems: tuple[RoboSystem, ...]
    trajectories: tuple[RoboTrajectory, ...]  # sorted by file name
    timegrid: FloatArray  # 201 points on [0, 2]
    rtol: float
    atol: float
    t_eval_points_per_step: int
    request_decimals: int
    limits: RoboLimits
    training_dir: Path

    @property
    def n_steps(self) -> int:
        return int(self.timegrid.shape[0]) - 1

    def system(self, name: str) -> RoboSystem:
        for system in self.systems:
            if system.name == name:
                return system
        raise KeyError(name)

    def trajectories_for(self, phase: PhaseName) -> tuple[RoboTrajectory, ...]:
        phase_selector(phase)
        return tuple(t for t in self.trajectories if select_phase(phase, t.phase))

    def systems_for(self, phase: PhaseName) -> tuple[RoboSystem, ...]:
        phase_selector(phase)
        return tuple(s for s in self.systems if select_phase(phase, s.phase))

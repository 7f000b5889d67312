"""Helpers for the ROBO simulator tests: reading the golden reference runs, the golden control law."""

from __future__ import annotations

import csv
from dataclasses import dataclass

import numpy as np

from simulators.bundle import FloatArray, RoboSystem, RoboTrack, RoboTrajectory, default_bundle_path

GOLDEN_DIR = default_bundle_path() / "golden" / "robo"
DEFAULT_FILES = sorted(p.name for p in GOLDEN_DIR.glob("*_default.csv"))


@dataclass(frozen=True)
class GoldenRun:
    """One reference run: its controls and, on every grid point, joint state and observation."""

    file: str
    system: str
    sequence: str
    controls: FloatArray  # (200, p), the file's own u columns
    states: FloatArray  # (201, 2q)
    observations: FloatArray  # (201, len(observation_columns))


def first_trajectory(track: RoboTrack, system: str) -> RoboTrajectory:
    """Trajectory ``_000`` of a system: the golden runs start from its initial state."""
    return next(t for t in track.trajectories if t.system == system and t.repetition == 0)


def read_golden(track: RoboTrack, name: str) -> GoldenRun:
    system_name, sequence, _ = name.removesuffix(".csv").rsplit("_", 2)
    system: RoboSystem = track.system(system_name)
    q, p = system.num_joints, system.control_dim
    with (GOLDEN_DIR / name).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == track.n_steps + 1
    assert all(row[f"u{j}"] == "" for row in rows[-1:] for j in range(1, p + 1))
    state_cols = [f"q{j}" for j in range(1, q + 1)] + [f"dq{j}" for j in range(1, q + 1)]
    return GoldenRun(
        file=name,
        system=system_name,
        sequence=sequence,
        controls=np.array([[float(r[f"u{j}"]) for j in range(1, p + 1)] for r in rows[:-1]]),
        states=np.array([[float(r[c]) for c in state_cols] for r in rows]),
        observations=np.array([[float(r[c]) for c in system.observation_columns] for r in rows]),
    )


def sine_controls(p: int, n_steps: int = 200, amplitude: float = 0.02) -> FloatArray:
    """The golden files' control law ``u_j(k) = 0.02 sin(0.1 k + j)``, computed."""
    k = np.arange(n_steps)[:, None]
    return amplitude * np.sin(0.1 * k + np.arange(p)[None, :])

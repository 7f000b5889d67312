"""Score CHEM controls for a phase: simulate the phase's instances, their loss terms and the means.

A phase's score is ``mean(J_dev) + mean(J_ctrl)`` over its instances (SPEC.md 1.8); the per-system
figures are the same means over a system's instances. Only the instances of the requested phase
are simulated (``"all"`` = every instance).

Two simulators give the same answer, bit for bit: ``method="lockstep"`` (the default, every
instance at once, :mod:`simulators.chem.lockstep_rk45`) and ``method="solve_ivp"`` (one scipy call
per instance and interval, :mod:`simulators.chem.reference`, the oracle).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from simulators.bundle import ChemInstance, ChemTrack, PhaseName
from simulators.chem.lockstep_rk45 import integrate_lockstep
from simulators.chem.loss import deviation_start_index, j_ctrl_rows, j_dev_rows
from simulators.chem.model import (
    FloatArray,
    fine_grid,
    inflows,
    interval_forcing,
    interval_t_eval,
    rhs,
)

__all__ = ["METHODS", "ChemScore", "Method", "score_controls", "simulate_y"]

Method = Literal["lockstep", "solve_ivp"]
METHODS: tuple[Method, ...] = ("lockstep", "solve_ivp")


@dataclass(frozen=True)
class ChemInstanceScore:
    """The two loss terms of one instance."""

    id: str
    system: str
    phase: str
    j_dev: float
    j_ctrl: float

    @property
    def score(self) -> float:
        return self.j_dev + self.j_ctrl

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "system": self.system,
            "phase": self.phase,
            "score": self.score,
            "j_dev": self.j_dev,
            "j_ctrl": self.j_ctrl,
        }


@dataclass(frozen=True)
class ChemSystemScore:
    """Means of the loss terms over one system's instances; ``score = j_dev + j_ctrl``."""

    name: str
    phase: str
    score: float
    j_dev: float
    j_ctrl: float
    n_instances: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)  # the fields, in their order


@dataclass(frozen=True)
class ChemScore:
    """The score of one phase, its per-system and per-instance terms, optionally the Y curves."""

    phase: PhaseName
    score: float
    j_dev_mean: float
    j_ctrl_mean: float
    systems: tuple[ChemSystemScore, ...]
    instances: tuple[ChemInstanceScore, ...]
    method: Method
    fine_grid: FloatArray | None = None  # (1901,), with keep_curves
    curves: FloatArray | None = None  # (n_scored, 1901) Y on the fine grid, rows like instances

    def as_dict(self, *, instances: bool = True, curves: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {
            "track": "chem",
            "phase": self.phase,
            "score": self.score,
            "j_dev_mean": self.j_dev_mean,
            "j_ctrl_mean": self.j_ctrl_mean,
            "method": self.method,
            "systems": [s.as_dict() for s in self.systems],
        }
        if instances:
            out["instances"] = [i.as_dict() for i in self.instances]
        if curves and self.curves is not None and self.fine_grid is not None:
            out["fine_grid"] = self.fine_grid.tolist()
            out["curves"] = self.curves.tolist()
        return out


def check_controls(track: ChemTrack, controls: Any) -> FloatArray:
    """``controls`` as a float64 ``(n_instances, control_dim)`` array; NaN allowed, +-inf not."""
    arr = np.asarray(controls, dtype=np.float64)
    expected = (len(track.instances), track.control_dim)
    if arr.shape != expected:
        raise ValueError(f"controls must have shape {expected}, got {arr.shape}")
    if np.isinf(arr).any():
        raise ValueError("controls must not be infinite")
    return arr


def simulate_y(
    track: ChemTrack, controls: FloatArray, rows: list[int], method: Method = "lockstep"
) -> tuple[FloatArray, FloatArray]:
    """``(fine_grid, Y)``: the response of the instances ``rows`` on the fine grid, ``(len(rows), 1901)``.

    ``controls`` is aligned with ``track.instances`` (raw values; clipping and NaN -> 0 happen here).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: expected one of {', '.join(METHODS)}")
    t_eval = interval_t_eval(track.timegrid, track.fine_resolution)
    selected = [track.instances[i] for i in rows]
    x0 = np.array([inst.x0 for inst in selected], dtype=np.float64).reshape(len(rows), -1)
    rates = np.array([track.systems[inst.sysid].rates for inst in selected], dtype=np.float64)
    inflow = inflows(controls[rows], track.control_matrix, track.control_clip)
    forcing = interval_forcing(inflow, t_eval.shape[0], track.n_impulse_intervals)
    if method == "lockstep":
        result = integrate_lockstep(
            rhs, x0, rates, forcing, t_eval, rtol=track.rtol, atol=track.atol, observe=(0,)
        )
        y = np.ascontiguousarray(result.observed[:, 0, :])
    else:
        from simulators.chem.reference import simulate_instance  # imports scipy.integrate

        y = np.empty((len(rows), t_eval.shape[0] * (t_eval.shape[1] - 1) + 1))
        for j, row in enumerate(rows):
            fine = simulate_instance(
                x0[j], rates[j], forcing[j], t_eval, rtol=track.rtol, atol=track.atol, instance=row
            )
            y[j] = fine[0]
    return fine_grid(t_eval), y


def _system_score(name: str, phase: str, scored: list[ChemInstanceScore]) -> ChemSystemScore:
    dev = float(np.mean([s.j_dev for s in scored]))
    ctrl = float(np.mean([s.j_ctrl for s in scored]))
    return ChemSystemScore(name, phase, dev + ctrl, dev, ctrl, len(scored))


def score_controls(
    track: ChemTrack,
    controls: Any,
    phase: PhaseName,
    *,
    keep_curves: bool = False,
    method: Method = "lockstep",
) -> ChemScore:
    """Score ``controls`` (``(n_instances, 8)``, aligned with ``track.instances``) for ``phase``.

    Raises ``ValueError`` for a malformed control array or phase and
    :class:`simulators.chem.model.SimulationError` if the integrator fails.
    """
    u = check_controls(track, controls)
    chosen: tuple[ChemInstance, ...] = track.instances_for(phase)
    index = {inst.id: i for i, inst in enumerate(track.instances)}
    rows = [index[inst.id] for inst in chosen]
    grid, y = simulate_y(track, u, rows, method)
    targets = np.array([inst.target for inst in chosen], dtype=np.float64)
    dev_terms = j_dev_rows(y, targets, grid, deviation_start_index(grid)).tolist()
    ctrl_terms = j_ctrl_rows(u[rows], track.control_clip, track.n_impulse_intervals).tolist()
    scored = tuple(
        ChemInstanceScore(id=inst.id, system=inst.system, phase=inst.phase, j_dev=d, j_ctrl=c)
        for inst, d, c in zip(chosen, dev_terms, ctrl_terms, strict=True)
    )
    systems = tuple(
        _system_score(system.name, system.phase, [s for s in scored if s.system == system.name])
        for system in track.systems_for(phase)
    )
    dev = float(np.mean([s.j_dev for s in scored]))
    ctrl = float(np.mean([s.j_ctrl for s in scored]))
    if keep_curves:
        y.setflags(write=False)
        grid.setflags(write=False)
    return ChemScore(
        phase=phase,
        score=dev + ctrl,
        j_dev_mean=dev,
        j_ctrl_mean=ctrl,
        systems=systems,
        instances=scored,
        method=method,
        fine_grid=grid if keep_curves else None,
        curves=y if keep_curves else None,
    )

"""The ROBO trajectory loss as the 2021 reference computes it (SPEC.md 2.7).

With ``P_k`` the end effector and ``T_k`` the target at ``t_k`` and ``u_k`` the control as received::

    dev^2  = sum_{k=1}^{200} ||T_k - P_k||^2 / 201     (200 terms, divided by 201; t_0 excluded)
    ctrl^2 = sum_{k=0}^{199} ||u_k||^2 / 200
    e          = ln 200 / (ln d_0 - ln d_L)
    scaled_dev = min((dev / d_L)^e / 2, 100)
    scaled_ctl = ctrl / c_L / 2
    loss       = min(scaled_dev + scaled_ctl, 100)

where ``d_L, c_L`` are the oracle LQR's dev and ctrl and ``d_0`` the zero input's dev on the same
trajectory (the ``.baselines`` store their squares). The LQR scores 0.5 + 0.5 = 1, the zero input
100. A NaN control (a step without a usable reply) makes ``ctrl`` and the loss NaN, as in 2021.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from simulators.bundle import Baselines, FloatArray

__all__ = ["TrajectoryResult", "trajectory_loss"]

LOSS_CAP = 100.0
#: ln 200: the zero input's deviation maps to a scaled deviation of 200 / 2 = 100.
_LOG_ZERO_RATIO = math.log(200.0)


@dataclass(frozen=True)
class TrajectoryResult:
    """The outcome of one trajectory: its loss terms and the path actually taken."""

    file: str
    system: str
    kind: str  # the robot kind, e.g. "Prismatic2"
    loss: float
    dev: float
    scaled_dev: float
    ctrl: float
    scaled_ctrl: float
    positions: FloatArray  # (201, 2) end effector at t_0..t_200
    controls: FloatArray  # (200, p) controls as received

    def as_dict(self) -> dict[str, Any]:
        """The scalar fields (no arrays), e.g. for a results row or JSON."""
        return {
            "file": self.file,
            "system": self.system,
            "kind": self.kind,
            "loss": self.loss,
            "dev": self.dev,
            "scaled_dev": self.scaled_dev,
            "ctrl": self.ctrl,
            "scaled_ctrl": self.scaled_ctrl,
        }


def _check_baselines(baselines: Baselines) -> None:
    if not (baselines.lqr_dev2 > 0 and baselines.lqr_ctrl2 > 0):
        raise ValueError(f"LQR baselines must be positive, got {baselines}")
    if not baselines.zero_dev2 > baselines.lqr_dev2:
        raise ValueError(f"the zero input's deviation must exceed the LQR's, got {baselines}")


def trajectory_loss(
    positions: FloatArray, target: FloatArray, controls: FloatArray, baselines: Baselines
) -> tuple[float, float, float, float, float]:
    """``(loss, dev, scaled_dev, ctrl, scaled_ctrl)`` of one trajectory (module docstring).

    ``positions`` and ``target`` are ``(n+1, 2)`` on the time grid, ``controls`` is ``(n, p)``.
    """
    positions = np.asarray(positions, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    controls = np.asarray(controls, dtype=np.float64)
    n = controls.shape[0]
    if controls.ndim != 2 or n == 0:
        raise ValueError(f"controls must be a non-empty (steps, p) array, got {controls.shape}")
    if positions.shape != (n + 1, 2) or target.shape != (n + 1, 2):
        raise ValueError(
            f"positions {positions.shape} and target {target.shape} must both be ({n + 1}, 2)"
        )
    _check_baselines(baselines)
    with np.errstate(over="ignore"):  # a path far off gives inf, capped below
        dev = math.sqrt(float(np.sum((target[1:] - positions[1:]) ** 2)) / (n + 1))
        ctrl = math.sqrt(float(np.sum(controls**2)) / n)
    d_lqr = math.sqrt(baselines.lqr_dev2)
    c_lqr = math.sqrt(baselines.lqr_ctrl2)
    d_zero = math.sqrt(baselines.zero_dev2)
    exponent = _LOG_ZERO_RATIO / (math.log(d_zero) - math.log(d_lqr))
    try:
        power = (dev / d_lqr) ** exponent
    except OverflowError:  # a wildly wrong path: the deviation term is capped anyway
        power = math.inf
    scaled_dev = _capped(power / 2)
    scaled_ctrl = ctrl / c_lqr / 2
    return _capped(scaled_dev + scaled_ctrl), dev, scaled_dev, ctrl, scaled_ctrl


def _capped(value: float) -> float:
    """``min(value, 100)``, keeping NaN (Python's ``min`` would depend on the argument order)."""
    return value if math.isnan(value) else min(value, LOSS_CAP)

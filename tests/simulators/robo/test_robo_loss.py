"""The trajectory loss of SPEC.md 2.7 on constructed cases whose answers can be checked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulators.bundle import Baselines
from simulators.robo import trajectory_loss

BASE = Baselines(lqr_dev2=0.01, lqr_ctrl2=0.0016, zero_dev2=4.0)
N = 200


def _target() -> np.ndarray:
    t = np.linspace(0.0, 2.0, N + 1)
    return np.column_stack([np.cos(t), np.sin(2 * t)])


def _path_with_dev(target: np.ndarray, dev: float) -> np.ndarray:
    """A path off the target by a constant vector such that sum_{k>=1} ||.||^2 / 201 = dev^2."""
    offset = dev * math.sqrt((N + 1) / N)
    path = target + np.array([0.6, -0.8]) * offset
    path[0] = target[0] + 5.0  # t_0 is not part of the deviation
    return path


def _controls_with_ctrl(ctrl: float, p: int = 3) -> np.ndarray:
    """Controls with sum ||u_k||^2 / 200 = ctrl^2."""
    u = np.zeros((N, p))
    u[::2, 0] = ctrl * math.sqrt(2.0)  # every other step, so that the 1/200 matters
    return u


def test_lqr_reproduction_scores_one() -> None:
    target = _target()
    d_lqr, c_lqr = math.sqrt(BASE.lqr_dev2), math.sqrt(BASE.lqr_ctrl2)
    loss, dev, scaled_dev, ctrl, scaled_ctrl = trajectory_loss(
        _path_with_dev(target, d_lqr), target, _controls_with_ctrl(c_lqr), BASE
    )
    assert dev == pytest.approx(d_lqr, rel=1e-14)
    assert ctrl == pytest.approx(c_lqr, rel=1e-14)
    assert scaled_dev == pytest.approx(0.5, rel=1e-13)
    assert scaled_ctrl == pytest.approx(0.5, rel=1e-13)
    assert loss == pytest.approx(1.0, rel=1e-13)


def test_zero_input_deviation_scores_hundred() -> None:
    target = _target()
    loss, _dev, scaled_dev, ctrl, scaled_ctrl = trajectory_loss(
        _path_with_dev(target, math.sqrt(BASE.zero_dev2)), target, np.zeros((N, 2)), BASE
    )
    assert (ctrl, scaled_ctrl) == (0.0, 0.0)
    assert scaled_dev == pytest.approx(100.0, rel=1e-12)
    assert loss == pytest.approx(100.0, rel=1e-12)


def test_power_scale_between_the_baselines() -> None:
    """Halfway on the log scale between d_L and d_0 scores sqrt(200)/2 (e maps the ratio to 200)."""
    target = _target()
    d_mid = math.sqrt(math.sqrt(BASE.lqr_dev2) * math.sqrt(BASE.zero_dev2))
    _, _, scaled_dev, _, _ = trajectory_loss(
        _path_with_dev(target, d_mid), target, np.zeros((N, 2)), BASE
    )
    assert scaled_dev == pytest.approx(math.sqrt(200) / 2, rel=1e-12)


def test_perfect_tracking_costs_only_control() -> None:
    target = _target()
    loss, dev, scaled_dev, ctrl, scaled_ctrl = trajectory_loss(
        target, target, _controls_with_ctrl(0.08), BASE
    )
    assert (dev, scaled_dev) == (0.0, 0.0)
    assert ctrl == pytest.approx(0.08, rel=1e-14)
    assert scaled_ctrl == pytest.approx(0.08 / 0.04 / 2, rel=1e-13)
    assert loss == scaled_ctrl


def test_caps() -> None:
    """The deviation term is capped at 100, the control term is not, their sum is."""
    target = _target()
    far = _path_with_dev(target, 50.0)
    _, _, scaled_dev, _, _ = trajectory_loss(far, target, np.zeros((N, 2)), BASE)
    assert scaled_dev == 100.0
    loss, _, scaled_dev, _, scaled_ctrl = trajectory_loss(
        target, target, _controls_with_ctrl(40.0), BASE
    )
    assert scaled_ctrl == pytest.approx(500.0)
    assert loss == 100.0
    loss, _, scaled_dev, _, _ = trajectory_loss(
        _path_with_dev(target, 1e200), target, np.zeros((N, 2)), BASE
    )
    assert (scaled_dev, loss) == (100.0, 100.0)


def test_nan_control_makes_the_loss_nan() -> None:
    target = _target()
    controls = np.zeros((N, 2))
    controls[17, 1] = np.nan  # one step without a usable reply
    loss, dev, _, ctrl, scaled_ctrl = trajectory_loss(target, target, controls, BASE)
    assert math.isnan(ctrl)
    assert math.isnan(scaled_ctrl)
    assert math.isnan(loss)
    assert dev == 0.0


def test_shapes_and_baselines_are_checked() -> None:
    target = _target()
    with pytest.raises(ValueError, match="must both be"):
        trajectory_loss(target[:-1], target, np.zeros((N, 2)), BASE)
    with pytest.raises(ValueError, match="controls"):
        trajectory_loss(target, target, np.zeros(N), BASE)
    with pytest.raises(ValueError, match="LQR baselines"):
        trajectory_loss(target, target, np.zeros((N, 2)), Baselines(0.0, 0.1, 1.0))
    with pytest.raises(ValueError, match="zero input"):
        trajectory_loss(target, target, np.zeros((N, 2)), Baselines(1.0, 0.1, 0.5))

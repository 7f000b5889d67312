"""One ROBO trajectory, stepped one control at a time by whoever drives the controller.

The harness asks an :class:`Episode` for the observation at ``t_k`` and the target for ``t_{k+1}``,
gets the controller's answer, and calls :meth:`Episode.advance` with it; after 200 steps
:meth:`Episode.result` gives the loss. The episode owns the exact state; it never rounds (the wire
protocol does).
"""

from __future__ import annotations

import math

import numpy as np

from simulators.bundle import FloatArray, RoboSystem, RoboTrack, RoboTrajectory
from simulators.robo.dynamics import generalised_force, model_for
from simulators.robo.kinematics import observer_for
from simulators.robo.loss import TrajectoryResult, trajectory_loss
from simulators.robo.stepper import StepError, WorkLimitError, WorkMeter, driver_named

__all__ = ["Episode", "SimulationDiverged"]


class SimulationDiverged(Exception):  # noqa: N818 - the name is the harness API
    """The state stopped being finite (or LSODA gave up) during the step ``step`` (0-based), or
    the step needed more simulator work than its bounds allow; ``rule`` says which."""

    def __init__(self, step: int, message: str, rule: str = "simulation_diverged") -> None:
        self.step = step
        self.rule = rule
        what = "diverged" if rule == "simulation_diverged" else "stopped"
        super().__init__(f"simulation {what} at step {step}: {message}")


class Episode:
    """One trajectory of one robot, stepped by the harness one control at a time.

    ``step`` is ``k``, the index of the current grid time ``t_k`` (0..200); the episode is
    :attr:`done` when ``step == track.n_steps``. ``driver`` picks the step driver: ``fast`` (the
    low-level LSODA routine) or ``solve_ivp`` (the reference call); both give identical numbers.
    ``work`` bounds the simulator's work on this trajectory (default: the stepper's bounds).
    """

    def __init__(
        self,
        track: RoboTrack,
        trajectory: RoboTrajectory,
        *,
        driver: str = "fast",
        work: WorkMeter | None = None,
    ) -> None:
        self.track = track
        self.trajectory = trajectory
        self.system: RoboSystem = track.system(trajectory.system)
        self.step = 0
        self._driver = driver_named(driver)
        self.work = work if work is not None else WorkMeter()
        self._model = model_for(self.system)
        self._observe = observer_for(self.system)
        observed = self.system.observed_indices  # None: the edition hides nothing
        self._observed = None if observed is None else np.array(observed, dtype=np.intp)
        self._times = [float(t) for t in track.timegrid]
        self._n_eval = track.t_eval_points_per_step
        self._rtol, self._atol = track.rtol, track.atol
        n_steps = track.n_steps
        self._state: FloatArray = np.array(trajectory.initial_state, dtype=np.float64)
        self._observation = self._observe(self._state)
        self._positions = np.full((n_steps + 1, 2), np.nan)
        self._positions[0] = self._observation[:2]
        self._controls = np.full((n_steps, self.system.control_dim), np.nan)

    @property
    def done(self) -> bool:
        return self.step == self.track.n_steps

    @property
    def time(self) -> float:
        """``t_k``, the time of the current state."""
        return self._times[self.step]

    def joint_state(self) -> FloatArray:
        """A copy of the exact joint state ``(q, dq)`` at ``t_k``."""
        return self._state.copy()

    def observation(self) -> FloatArray:
        """The exact observation at ``t_k`` in ``observation_columns`` order (a copy; unrounded).

        Columns an edition hides are left out; the loss always uses the true end effector.
        """
        if self._observed is not None:
            return self._observation[self._observed]
        return self._observation.copy()

    def position(self) -> FloatArray:
        """The end effector at ``t_k`` (``observation()[:2]``)."""
        return self._observation[:2].copy()

    def target_next(self) -> FloatArray:
        """The target point for ``t_{k+1}``: what the 2021 harness sends with the request at step k."""
        if self.done:
            raise RuntimeError(
                f"{self.trajectory.file}: the episode is over, there is no next target"
            )
        return np.array(self.trajectory.target[self.step + 1])

    def advance(self, u: FloatArray) -> None:
        """Hold control ``u`` (shape ``(p,)``, as received) on ``[t_k, t_{k+1}]`` and step the robot.

        ``u`` is recorded for the control cost as given; non-finite entries are simulated as the
        reference does (NaN force -> 0, infinities clipped) and make the trajectory's loss NaN.
        Raises ``ValueError`` for a wrong shape, :class:`SimulationDiverged` when the step fails,
        ends in a non-finite state or would exceed a work bound (its ``rule`` says which); in each
        case the step is not taken and nothing is recorded.
        """
        if self.done:
            raise RuntimeError(f"{self.trajectory.file}: the episode is over")
        u = np.asarray(u, dtype=np.float64)
        p = self.system.control_dim
        if u.shape != (p,):
            raise ValueError(
                f"{self.system.name} takes {p} controls per step, got an array of shape {u.shape}"
            )
        k = self.step
        rhs = self._model.rhs(generalised_force(self.system, u))
        try:
            state = self._driver(
                rhs,
                self._state,
                self._times[k],
                self._times[k + 1],
                self._rtol,
                self._atol,
                self._n_eval,
                self.work,
            )
        except WorkLimitError as exc:
            raise SimulationDiverged(k, f"{self.trajectory.file}: {exc}", exc.rule) from None
        except StepError as exc:
            raise SimulationDiverged(k, f"{self.trajectory.file}: {exc}") from None
        if not all(math.isfinite(v) for v in state.tolist()):
            raise SimulationDiverged(
                k, f"{self.trajectory.file}: non-finite state at t={self._times[k + 1]}"
            )
        self._controls[k] = u
        self._state = state
        self._observation = self._observe(state)
        self._positions[k + 1] = self._observation[:2]
        self.step = k + 1

    def result(self) -> TrajectoryResult:
        """The trajectory's loss and path; only after the last step."""
        if not self.done:
            raise RuntimeError(
                f"{self.trajectory.file}: result() before the end (step {self.step} of "
                f"{self.track.n_steps})"
            )
        loss, dev, scaled_dev, ctrl, scaled_ctrl = trajectory_loss(
            self._positions, self.trajectory.target, self._controls, self.trajectory.baselines
        )
        positions, controls = self._positions.copy(), self._controls.copy()
        positions.setflags(write=False)
        controls.setflags(write=False)
        return TrajectoryResult(
            file=self.trajectory.file,
            system=self.system.name,
            kind=self.system.kind,
            loss=loss,
            dev=dev,
            scaled_dev=scaled_dev,
            ctrl=ctrl,
            scaled_ctrl=scaled_ctrl,
            positions=positions,
            controls=controls,
        )

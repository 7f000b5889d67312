"""One controller driven through its block of trajectories: connect, then for each of the 200
steps send the request, wait for the answer within the step's budget (its own time, split from
platform time by :mod:`sandbox.timing`), and step the trusted simulator; late answers, reruns of
a trajectory the platform stalled, and every way a controller can fail are decided here."""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final, Protocol

import numpy as np

from sandbox import timing
from sandbox.budgets import Budgets
from sandbox.channel import (
    CancelledError,
    Channel,
    ChannelProtocolError,
    ControllerExitedError,
    StartupStalledError,
    StartupTimeoutError,
)
from sandbox.harness_outcome import (
    HarnessError,
    HarnessFailure,
    JobOutcome,
    LateStep,
    TrajectoryRun,
)
from sandbox.priority import promote_thread
from sandbox.protocol import MAX_REPLY_BYTES, ReplyError, decode_reply, encode_request
from sandbox.runners import RunnerConfig
from sandbox.runners.base import ControllerHandle, LaunchSpec, RunnerError
from sandbox.verdicts import Verdict
from simulators.bundle import FloatArray, RoboTrack, RoboTrajectory
from simulators.robo.episode import Episode, SimulationDiverged
from simulators.robo.loss import TrajectoryResult

__all__ = ["MAX_MESSAGE_BYTES", "EpisodeFactory", "EpisodeLike", "default_episode", "run_job"]

log = logging.getLogger(__name__)

#: libzmq drops a connection whose peer sends a message larger than this
MAX_MESSAGE_BYTES: Final = 16 * MAX_REPLY_BYTES


class EpisodeLike(Protocol):
    """What the harness needs of a simulated trajectory (``simulators.robo.episode.Episode``)."""

    step: int

    @property
    def done(self) -> bool: ...

    def observation(self) -> FloatArray: ...

    def target_next(self) -> FloatArray: ...

    def advance(self, u: FloatArray) -> None: ...

    def result(self) -> TrajectoryResult: ...


EpisodeFactory = Callable[[RoboTrack, RoboTrajectory], EpisodeLike]


def default_episode(track: RoboTrack, trajectory: RoboTrajectory) -> EpisodeLike:
    return Episode(track, trajectory)


# ------------------------------------------------------------------------------------------
# One controller


class _StalledError(Exception):
    """The platform held an answer past the wall-clock backstop, the controller within budget."""

    def __init__(self, step: int, wall_s: float, own_s: float, budget_s: float) -> None:
        self.step = step
        self.wall_s = wall_s
        self.own_s = own_s
        self.budget_s = budget_s
        super().__init__(f"step {step}: {wall_s:.3f} s without an answer, {own_s:.3f} s own time")

    def as_dict(self) -> dict[str, Any]:
        return {"step": self.step, "wall_s": self.wall_s, "own_s": self.own_s,
                "budget_s": self.budget_s}  # fmt: skip


@dataclass
class _Late:
    step: int
    budget_s: float
    request_id: int
    parts: timing.Split | None
    cause: str
    answered_after_s: float | None = None  # it came, but over the budget of own time


#: the shortest wait between two looks at the controller's own time while an answer is due
_MIN_WAIT_S: Final = 0.001
#: the longest wait without a look at the controller and at a cancel request
_LOOK_S: Final = 1.0
#: a poll that returns within this found the answer already there
_INSTANT_S: Final = 0.001
#: two looks this far apart confirm a late answer: longer than a scheduler tick (4 ms at 250 Hz),
#: after which a running thread's CPU time has advanced
_CONFIRM_S: Final = 0.005


class _Driver:
    """Runs a block of trajectories against one started controller."""

    def __init__(
        self,
        job: int,
        handle: ControllerHandle,
        track: RoboTrack,
        budgets: Budgets,
        total_budget_s: float,
        episode_factory: EpisodeFactory,
        should_stop: Callable[[], bool],
    ) -> None:
        self.job = job
        self.handle = handle
        self.track = track
        self.budgets = budgets
        self.total_left = total_budget_s
        self.episode_factory = episode_factory
        self.should_stop = should_stop
        self.channel = Channel(handle, MAX_MESSAGE_BYTES)
        # after the channel: its I/O thread exists now, and gets the harness's priority
        self.harness = timing.HarnessThreads(on_found=promote_thread)
        #: request id -> (trajectory, step), for requests of the current and previous trajectory
        self._asked: dict[int, tuple[str, int]] = {}
        #: the controller's times at its previous answer (or at connecting)
        self._last: timing.TaskSample | None = None
        self.core: int | None = None
        self._steal: timing.StealClock | None = None

    def connect(self) -> float:
        start = timing.TaskSample(0.0)  # the container is new: all its time is this wait's
        budgets = self.budgets
        checked = [-1.0, 0.0]  # wall time and own time at the last measurement

        def own_time(waited: float) -> float:
            if waited - checked[0] >= 0.1:  # a measurement costs ~0.1 ms: ten a second
                after = self.handle.task_sample()
                checked[:] = [waited, timing.split(waited, start, after).own_s]
            return checked[1] + (waited - checked[0])

        try:
            waited = self.channel.wait_bound(
                budgets.startup_s,
                self.should_stop,
                own_time=own_time,
                backstop_s=budgets.backstop(budgets.startup_s),
            )
        except ChannelProtocolError as exc:
            raise self._fail(Verdict.PROTOCOL_ERROR, exc.rule, exc.message) from None
        except ControllerExitedError as exc:
            raise self._exited(exc, None, None) from None
        except StartupStalledError as exc:
            raise self._fail(Verdict.PLATFORM_ERROR, "startup_stalled", str(exc)) from None
        except StartupTimeoutError as exc:
            raise self._fail(Verdict.TIMEOUT, "startup_timeout", str(exc)) from None
        except CancelledError as exc:
            raise self._fail(Verdict.PLATFORM_ERROR, "cancelled", str(exc)) from None
        self._last = self.handle.task_sample()
        return waited

    def run(self, trajectory: RoboTrajectory) -> TrajectoryRun:
        """One trajectory; rerun from its start (at most ``max_reruns`` times) when the platform
        stalls an answer past the backstop, then ``platform_error``."""
        reruns: list[dict[str, Any]] = []
        total_before = self.total_left
        while True:
            try:
                run = self._mapped(trajectory)
            except _StalledError as stall:
                reruns.append(stall.as_dict())
                self.total_left = total_before  # a stalled attempt costs the controller nothing
                if len(reruns) > self.budgets.max_reruns:
                    raise self._fail(
                        Verdict.PLATFORM_ERROR,
                        "platform_stalled",
                        f"the platform held the controller's answer past the wall-clock backstop "
                        f"({stall.wall_s:.3f} s, of which {stall.own_s:.3f} s were the "
                        f"controller's own) on {len(reruns)} attempts; retried later",
                        trajectory.file,
                        stall.step,
                    ) from None
                log.warning(
                    "trajectory %s stalled by the platform (%s); rerunning it from the start",
                    trajectory.file,
                    stall,
                )
                continue
            run.reruns = reruns
            run.core = self.core
            return run

    def _mapped(self, trajectory: RoboTrajectory) -> TrajectoryRun:
        key = trajectory.file
        try:
            return self._run(trajectory)
        except ChannelProtocolError as exc:
            raise self._fail(
                Verdict.PROTOCOL_ERROR, exc.rule, exc.message, key, self._step
            ) from None
        except ControllerExitedError as exc:
            where, step = self._oldest_unanswered() or (key, self._step)
            raise self._exited(exc, where, step) from None
        except ReplyError as exc:
            raise self._fail(
                Verdict.PROTOCOL_ERROR, exc.rule, exc.message, key, self._step
            ) from None
        except SimulationDiverged as exc:
            raise self._fail(
                Verdict.SIMULATION_DIVERGED, exc.rule, str(exc), key, exc.step
            ) from None
        except CancelledError as exc:
            raise self._fail(
                Verdict.PLATFORM_ERROR, "cancelled", str(exc), key, self._step
            ) from None

    _step: int | None = None

    def _oldest_unanswered(self) -> tuple[str, int] | None:
        """Where a dead controller died: the first request it never answered (it may have been
        declared late before the death was noticed)."""
        pending = [rid for rid in self.channel.outstanding if rid in self._asked]
        return self._asked[min(pending)] if pending else None

    def _exchange(
        self, request: bytes, limit: float, allowed: float, step: int
    ) -> tuple[bytes | None, timing.Split, int]:
        """Send one request and wait for its answer: until the controller's own time exceeds
        ``limit`` (wall time, under ``strict_2021``), or a stall past the backstop. Returns the
        reply (None: late, zero control), the split of the wait and the request id.

        The kernel reports a thread's wait for the CPU only when the wait ends, so before a step
        is declared late the controller is looked at twice, ``_CONFIRM_S`` apart: late only if
        no thread of it sat runnable all that time without running (an unreported wait)."""
        strict = self.budgets.strict_2021
        before = self.handle.task_sample()
        last = self._last
        between = max(0.0, before.cpu_s - last.cpu_s) if before and last else 0.0
        h_before = self.harness.sample()
        backstop = self.budgets.backstop(allowed)
        steal = self._steal_clock()
        stolen_at_send = steal.seconds() if steal is not None else None

        def stolen() -> float:
            now = steal.seconds() if steal is not None else None
            return 0.0 if now is None or stolen_at_send is None else now - stolen_at_send

        rid, sent = self.channel.send(request, limit if strict else backstop)
        platform_known = 0.0
        looked: tuple[float, timing.TaskSample] | None = None  # the last look, and when
        settled = False
        parts: timing.Split | None = None
        latest: timing.TaskSample | None = None
        reply: bytes | None = None
        # harness samples before the last two polls, when they started and when the poll before
        # each returned: an answer found at once by a poll arrived while the harness was busy
        # since the previous poll (its own work, an engine call, or waiting for the CPU after
        # that poll's timeout), and that time was the platform's
        polled: list[tuple[float, dict[int, tuple[float, float]], float]] = [
            (sent, h_before, sent)
        ] * 2

        def before_poll() -> None:
            previous_end = max(sent, self.channel.poll_returned_at)
            polled[:] = [polled[1], (time.perf_counter(), self.harness.sample(), previous_end)]

        def harness_held() -> tuple[dict[int, tuple[float, float]], float]:
            """The harness sample to count run-queue waits from, and its busy time to add."""
            started, _, previous_end = polled[1]
            if time.perf_counter() - started < _INSTANT_S:
                return polled[0][1], max(0.0, started - previous_end)
            return polled[1][1], 0.0

        while True:
            if self.should_stop():
                raise CancelledError("the evaluation was cancelled")
            elapsed = time.perf_counter() - sent
            if strict:
                timeout = limit - elapsed
                if timeout <= 0:
                    break
            else:
                own_now = between + elapsed - platform_known
                if own_now > limit and (settled or before is None):
                    if parts is not None:  # the split at the decision, as the decision saw it
                        parts = dataclasses.replace(
                            parts, wall_s=elapsed, platform_s=platform_known
                        )
                    break
                if elapsed >= backstop:
                    raise _StalledError(step, elapsed, own_now, limit)
                if own_now > limit:
                    timeout = _CONFIRM_S
                else:
                    timeout = max(_MIN_WAIT_S, min(limit - own_now, backstop - elapsed))
            reply = self.channel.wait(rid, min(timeout, _LOOK_S), before_poll)
            if reply is not None:
                break
            if strict or before is None:
                continue
            latest = self.handle.task_sample(states=True)
            now = time.perf_counter() - sent
            h_wait = timing.harness_delay(h_before, self.harness.sample(), polled[1][1])
            parts = timing.split(
                now, before, latest, harness_wait_s=h_wait, between_cpu_s=between,
                stolen_s=stolen(),
            )  # fmt: skip
            platform_known = parts.platform_s
            if latest is None:
                settled = True
            else:
                gap = now - looked[0] if looked is not None else math.inf
                settled = (
                    looked is not None
                    and gap <= 2.5 * _CONFIRM_S
                    and not latest.pending_wait(looked[1], gap)
                )
                looked = (now, latest)
        if reply is None and parts is not None and not strict:
            self._last = latest if latest is not None else self._last
            return None, parts, rid
        wall = time.perf_counter() - sent
        since, busy = harness_held()
        after = self.handle.task_sample()
        h_wait = timing.harness_delay(h_before, self.harness.sample(), since) + busy
        final = timing.split(wall, before, after, harness_wait_s=h_wait, between_cpu_s=between)
        if not strict and final.own_s > limit and stolen_at_send is not None:
            final = timing.split(
                wall, before, after, harness_wait_s=h_wait, between_cpu_s=between,
                stolen_s=stolen(),
            )  # fmt: skip
        self._last = after if after is not None else self._last
        return reply, final, rid

    def _steal_clock(self) -> timing.StealClock | None:
        """The steal clock of the controller's core (pinned episodes only)."""
        if self.core is None:
            return None
        if self._steal is None:
            self._steal = timing.StealClock(self.core)
        return self._steal

    def _run(self, trajectory: RoboTrajectory) -> TrajectoryRun:
        track, budgets = self.track, self.budgets
        system = track.system(trajectory.system)
        p = system.control_dim
        n_steps = track.n_steps
        episode = self.episode_factory(track, trajectory)
        outstanding = self.channel.outstanding
        self._asked = {rid: at for rid, at in self._asked.items() if rid in outstanding}
        wait_s = np.zeros(n_steps)
        own_s = np.zeros(n_steps)
        platform_s = np.zeros(n_steps)
        cpu_s = np.full(n_steps, np.nan)
        step_s = np.zeros(n_steps)
        late: list[_Late] = []
        consecutive = 0
        spent = 0.0  # own time of this trajectory
        total_left = self.total_left
        cpu_before = self.handle.cpu_seconds()
        started = time.perf_counter()
        for k in range(n_steps):
            self._step = k
            if self.should_stop():
                raise CancelledError("the evaluation was cancelled")
            t0 = time.perf_counter()
            request = encode_request(
                system.name, k == 0, p, episode.observation(), episode.target_next()
            )
            allowed = budgets.answer_deadline(k, n_steps)
            trajectory_left = budgets.per_trajectory_s - spent
            limit = min(allowed, trajectory_left, total_left)
            self._asked[self.channel.next_id] = (trajectory.file, k)
            reply, parts, rid = self._exchange(request, limit, allowed, k)
            charged = parts.wall_s if budgets.strict_2021 else parts.own_s
            spent += charged
            total_left -= charged
            wait_s[k] = parts.wall_s
            own_s[k] = parts.own_s
            platform_s[k] = parts.platform_s
            if self.handle.cheap_cpu:
                cpu_s[k] = parts.controller_cpu_s
            over = reply is None or (not budgets.strict_2021 and parts.own_s > limit)
            if over:
                cpu = parts.controller_cpu_s if self.handle.cheap_cpu else None
                late.append(
                    _Late(
                        k, limit, rid, parts, timing.late_cause(parts.own_s, cpu, limit),
                        None if reply is None else parts.wall_s,
                    )
                )  # fmt: skip
                if limit < allowed:
                    which = "trajectory" if trajectory_left <= total_left else "total"
                    budget = budgets.per_trajectory_s if which == "trajectory" else None
                    raise self._timeout(
                        f"{which}_budget",
                        f"the controller used up the {which} budget"
                        + (f" of {budget:g} s" if budget else "")
                        + " of its own time waiting for answers",
                        trajectory.file,
                        k,
                        self._late_steps(late),
                    )
                if budgets.strict_2021:
                    raise self._timeout(
                        "late_answer",
                        f"no answer within {allowed:.3f} s (strict 2021 rules abort on the "
                        "first late answer)",
                        trajectory.file,
                        k,
                        self._late_steps(late[-1:]),
                    )
                consecutive += 1
                if consecutive >= budgets.max_consecutive_late:
                    raise self._timeout(
                        "too_many_late_answers",
                        f"{consecutive} answers in a row missed their budget "
                        f"(first answer {budgets.first_answer_s:g} s, later ones "
                        f"{budgets.step_answer_s * 1000:g} ms of the controller's own time)",
                        trajectory.file,
                        k,
                        self._late_steps(late),
                        last=consecutive,
                    )
                u = np.zeros(p)
            else:
                assert reply is not None
                consecutive = 0
                u = decode_reply(reply, p)
            episode.advance(u)
            step_s[k] = time.perf_counter() - t0
        self._step = None
        self.total_left = total_left
        result = episode.result()
        cpu_after = self.handle.cpu_seconds()
        cpu = None if cpu_before is None or cpu_after is None else max(0.0, cpu_after - cpu_before)
        return TrajectoryRun(
            result=result,
            job=self.job,
            answer_seconds=float(math.fsum(wait_s)),
            wall_seconds=time.perf_counter() - started,
            late_steps=self._late_steps(late),
            wait_s=wait_s,
            step_s=step_s,
            cpu_seconds=cpu,
            own_s=own_s,
            platform_s=platform_s,
            cpu_s=cpu_s,
        )

    def _late_steps(self, late: list[_Late]) -> list[LateStep]:
        """The late records as :class:`LateStep` (with arrival times of the discarded answers
        that came in the meantime)."""
        stale = self.channel.stale
        out = []
        for x in late:
            parts = x.parts
            measured = parts is not None and self.handle.cheap_cpu
            out.append(
                LateStep(
                    x.step,
                    x.budget_s,
                    x.answered_after_s
                    if x.answered_after_s is not None
                    else stale.get(x.request_id),
                    parts.controller_cpu_s if measured and parts is not None else None,
                    parts.own_s if parts is not None else None,
                    parts.platform_s if parts is not None else None,
                    x.cause,
                )
            )
        return out

    def _timeout(
        self,
        rule: str,
        message: str,
        trajectory: str,
        step: int,
        late: list[LateStep],
        *,
        last: int | None = None,
    ) -> HarnessError:
        """A ``timeout`` failure whose message says, for the last ``last`` (default: all) of
        ``late``, the own time charged and how much of it was CPU: about all of it means the
        controller was computing; about none that it slept or hung."""
        recent = late[-last:] if last else late
        cpus = [x.controller_cpu_s for x in recent]
        if recent and all(c is not None for c in cpus):
            own = sum(x.own_s if x.own_s is not None else x.budget_s for x in recent)
            platform = sum(x.platform_s or 0.0 for x in recent)
            used = sum(c for c in cpus if c is not None)
            message += (
                f"; for {'that answer' if len(recent) == 1 else 'those answers'} the "
                f"controller was charged {own:.3f} s of its own time, of which it used "
                f"{used:.3f} s of CPU (and the machine kept it waiting {platform:.3f} s more, "
                "not charged)"
            )
        return HarnessError(
            HarnessFailure(Verdict.TIMEOUT, rule, message, trajectory, step, tuple(late))
        )

    def _exited(
        self, exc: ControllerExitedError, trajectory: str | None, step: int | None
    ) -> HarnessError:
        if exc.exit.oom_killed:
            return self._fail(
                Verdict.MEMORY_LIMIT,
                "memory_limit",
                "the controller was killed for exceeding its memory limit",
                trajectory,
                step,
            )
        rule = "exited_before_binding" if exc.before_bind else "controller_exited"
        return self._fail(Verdict.RUNTIME_ERROR, rule, str(exc), trajectory, step)

    def _fail(
        self,
        verdict: Verdict,
        rule: str,
        message: str,
        trajectory: str | None = None,
        step: int | None = None,
    ) -> HarnessError:
        return HarnessError(HarnessFailure(verdict, rule, message, trajectory, step))

    def close(self) -> None:
        self.channel.close()
        if self._steal is not None:
            self._steal.close()


def run_job(
    job: int,
    trajectories: Sequence[RoboTrajectory],
    *,
    track: RoboTrack,
    runner_config: RunnerConfig,
    spec: LaunchSpec,
    budgets: Budgets,
    total_budget_s: float,
    episode_factory: EpisodeFactory | None = None,
    on_trajectory: Callable[[TrajectoryRun], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    core: int | None = None,
) -> JobOutcome:
    """Start one controller, run ``trajectories`` in order, stop it; never raises for the controller."""
    outcome = JobOutcome(job)
    factory = episode_factory or default_episode
    try:
        runner = runner_config.create(reap=False)
    except RunnerError as exc:
        outcome.failure = HarnessFailure(Verdict.PLATFORM_ERROR, "runner_unavailable", str(exc))
        return outcome
    handle: ControllerHandle | None = None
    driver: _Driver | None = None
    try:
        handle = runner.start(spec)
        driver = _Driver(job, handle, track, budgets, total_budget_s, factory, should_stop)
        driver.core = core
        outcome.startup_seconds = driver.connect()
        for trajectory in trajectories:
            run = driver.run(trajectory)
            outcome.runs.append(run)
            if on_trajectory is not None:
                on_trajectory(run)
    except HarnessError as exc:
        outcome.failure = exc.failure
    except RunnerError as exc:
        outcome.failure = HarnessFailure(Verdict.PLATFORM_ERROR, "runner_failed", str(exc))
    finally:
        if driver is not None:
            driver.close()
        if handle is not None:
            _record_end(outcome, handle)
        runner.close()
    return outcome


def _record_end(outcome: JobOutcome, handle: ControllerHandle) -> None:
    """Stop the controller and record its CPU time, exit and log; a runtime error of a controller
    the kernel killed for its memory is the memory limit's verdict."""
    outcome.cpu_seconds = handle.cpu_seconds()
    outcome.exit = handle.stop()
    outcome.log_tail = handle.log.tail()
    outcome.log_bytes = handle.log.total_bytes
    f = outcome.failure
    if (
        f is not None
        and f.verdict is Verdict.RUNTIME_ERROR
        and outcome.exit is not None
        and outcome.exit.oom_killed
    ):
        outcome.failure = HarnessFailure(
            Verdict.MEMORY_LIMIT,
            "memory_limit",
            "the controller was killed for exceeding its memory limit",
            f.trajectory,
            f.step,
        )

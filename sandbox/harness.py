"""The episode harness: drive a controller through every trajectory of a phase, within budgets.

One controller process serves its trajectories in order, as in 2021 (the stock wrapper builds a
fresh ``controller`` object on every ``init``). For each of the 200 steps of a trajectory the
harness sends the observation at ``t_k`` and the target for ``t_{k+1}``, waits for the answer with
the remaining budget (:class:`sandbox.channel.Channel` never blocks), and steps the trusted
simulator (:class:`simulators.robo.episode.Episode`) in the worker. Budgets and what a miss means
are described in :mod:`sandbox.budgets`.

``jobs > 1`` splits the trajectories into contiguous blocks, one controller (container) and one
worker process per block (the simulator is Python code: threads would share one core). Each
trajectory's result depends only on the replies to its own requests, so the score is
bit-identical whatever the number of jobs; the blocks are fixed, not work-stolen, so a controller
that keeps state across trajectories sees the same sequence on every run with the same ``jobs``.

Any failure ends the evaluation: the jobs holding later trajectories are stopped, those holding
earlier ones run on, so the reported failure is the earliest in file order, as with one job.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, Protocol

import numpy as np

from sandbox.budgets import Budgets
from sandbox.channel import (
    CancelledError,
    Channel,
    ChannelProtocolError,
    ControllerExitedError,
    StartupTimeoutError,
)
from sandbox.jobs import JobProcess, events
from sandbox.protocol import MAX_REPLY_BYTES, ReplyError, decode_reply, encode_request
from sandbox.runners import RunnerConfig
from sandbox.runners.base import ControllerHandle, ExitInfo, LaunchSpec, RunnerError
from sandbox.verdicts import Verdict
from simulators.bundle import FloatArray, RoboTrack, RoboTrajectory
from simulators.robo.episode import Episode, SimulationDiverged
from simulators.robo.loss import TrajectoryResult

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


@dataclass(frozen=True)
class LateStep:
    """A step whose answer missed its budget: zero control was applied instead."""

    step: int
    budget_s: float
    #: when the discarded answer arrived (seconds after the request); None if it never came
    answered_after_s: float | None = None
    #: CPU seconds the controller used while we waited: near ``budget_s`` means the controller
    #: was computing, near 0 that it slept or the machine did not run it (None: not measured)
    controller_cpu_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "budget_s": self.budget_s,
            "answered_after_s": self.answered_after_s,
            "controller_cpu_s": self.controller_cpu_s,
        }


@dataclass
class TrajectoryRun:
    """One trajectory's result with its timings."""

    result: TrajectoryResult
    job: int
    answer_seconds: float  # time spent waiting for answers (what budgets count)
    wall_seconds: float
    late_steps: list[LateStep]
    wait_s: FloatArray  # per step: request sent -> answer received (or budget, when late)
    step_s: FloatArray  # per step: encode + round trip + decode + simulation
    cpu_seconds: float | None  # the controller's CPU time during this trajectory

    @property
    def file(self) -> str:
        return self.result.file

    def timings(self) -> dict[str, Any]:
        """Scalar timings for provenance (per-step arrays summarised)."""
        return {
            "trajectory": self.file,
            "job": self.job,
            "answer_seconds": self.answer_seconds,
            "wall_seconds": self.wall_seconds,
            "controller_cpu_seconds": self.cpu_seconds,
            "late_steps": [late.as_dict() for late in self.late_steps],
            "step_ms_p50": float(np.percentile(self.step_s, 50) * 1e3),
            "step_ms_max": float(self.step_s.max() * 1e3),
            "answer_ms_p50": float(np.percentile(self.wait_s, 50) * 1e3),
            "answer_ms_max": float(self.wait_s.max() * 1e3),
        }


@dataclass(frozen=True)
class HarnessFailure:
    """Why an evaluation ended without a score, and where.

    ``late_steps``: the missed answers of the trajectory in progress (a timeout's evidence, with
    the controller's CPU time during each wait, so that a stalled machine can be told from a
    controller that was computing)."""

    verdict: Verdict
    rule: str
    message: str
    trajectory: str | None = None
    step: int | None = None
    late_steps: tuple[LateStep, ...] = ()

    def describe(self) -> str:
        where = []
        if self.trajectory is not None:
            where.append(f"trajectory {self.trajectory}")
        if self.step is not None:
            where.append(f"step {self.step}")
        return self.message + (f" ({', '.join(where)})" if where else "")


class HarnessError(Exception):
    def __init__(self, failure: HarnessFailure) -> None:
        self.failure = failure
        super().__init__(failure.describe())


@dataclass
class JobOutcome:
    """What one controller did: its trajectories, or how it failed, and its output."""

    job: int
    runs: list[TrajectoryRun] = field(default_factory=list)
    failure: HarnessFailure | None = None
    log_tail: str = ""
    log_bytes: int = 0
    cpu_seconds: float | None = None
    exit: ExitInfo | None = None
    startup_seconds: float | None = None


@dataclass
class HarnessOutcome:
    runs: list[TrajectoryRun]  # sorted by trajectory file
    failure: HarnessFailure | None
    jobs: list[JobOutcome]

    @property
    def late_steps(self) -> int:
        return sum(len(run.late_steps) for run in self.runs)


# ------------------------------------------------------------------------------------------
# One controller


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
        #: request id -> (trajectory, step), for requests of the current and previous trajectory
        self._asked: dict[int, tuple[str, int]] = {}

    def connect(self) -> float:
        try:
            return self.channel.wait_bound(self.budgets.startup_s, self.should_stop)
        except ChannelProtocolError as exc:
            raise self._fail(Verdict.PROTOCOL_ERROR, exc.rule, exc.message) from None
        except ControllerExitedError as exc:
            raise self._exited(exc, None, None) from None
        except StartupTimeoutError as exc:
            raise self._fail(Verdict.TIMEOUT, "startup_timeout", str(exc)) from None
        except CancelledError as exc:
            raise self._fail(Verdict.PLATFORM_ERROR, "cancelled", str(exc)) from None

    def run(self, trajectory: RoboTrajectory) -> TrajectoryRun:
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

    def _run(self, trajectory: RoboTrajectory) -> TrajectoryRun:
        track, budgets = self.track, self.budgets
        system = track.system(trajectory.system)
        p = system.control_dim
        n_steps = track.n_steps
        episode = self.episode_factory(track, trajectory)
        outstanding = self.channel.outstanding
        self._asked = {rid: at for rid, at in self._asked.items() if rid in outstanding}
        wait_s = np.zeros(n_steps)
        step_s = np.zeros(n_steps)
        late: list[tuple[int, float, int, float | None]] = []  # step, budget, request id, cpu
        per_step_cpu = self.handle.cheap_cpu
        consecutive = 0
        spent = 0.0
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
            limit = min(allowed, trajectory_left, self.total_left)
            cpu_at_send = self.handle.cpu_seconds() if per_step_cpu else None
            self._asked[self.channel.next_id] = (trajectory.file, k)
            answer = self.channel.ask(request, limit)
            spent += answer.waited_s
            self.total_left -= answer.waited_s
            wait_s[k] = answer.waited_s
            if answer.reply is None:
                cpu_now = self.handle.cpu_seconds() if per_step_cpu else None
                used = None if cpu_now is None or cpu_at_send is None else cpu_now - cpu_at_send
                late.append((k, min(allowed, limit), answer.request_id, used))
                if limit < allowed:
                    which = "trajectory" if trajectory_left <= self.total_left else "total"
                    budget = budgets.per_trajectory_s if which == "trajectory" else None
                    raise self._timeout(
                        f"{which}_budget",
                        f"the controller used up the {which} budget"
                        + (f" of {budget:g} s" if budget else "")
                        + " waiting for answers",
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
                        f"{budgets.step_answer_s * 1000:g} ms)",
                        trajectory.file,
                        k,
                        self._late_steps(late),
                        last=consecutive,
                    )
                u = np.zeros(p)
            else:
                consecutive = 0
                u = decode_reply(answer.reply, p)
            episode.advance(u)
            step_s[k] = time.perf_counter() - t0
        self._step = None
        result = episode.result()
        cpu_after = self.handle.cpu_seconds()
        cpu = None if cpu_before is None or cpu_after is None else max(0.0, cpu_after - cpu_before)
        return TrajectoryRun(
            result=result,
            job=self.job,
            answer_seconds=spent,
            wall_seconds=time.perf_counter() - started,
            late_steps=self._late_steps(late),
            wait_s=wait_s,
            step_s=step_s,
            cpu_seconds=cpu,
        )

    def _late_steps(self, late: list[tuple[int, float, int, float | None]]) -> list[LateStep]:
        """``(step, budget, request id, cpu)`` records as :class:`LateStep` (with arrival times
        of the discarded answers that came in the meantime)."""
        stale = self.channel.stale
        return [LateStep(k, budget, stale.get(rid), cpu) for k, budget, rid, cpu in late]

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
        """A ``timeout`` failure whose message says how much CPU the controller used while we
        waited for the last ``last`` (default: all) of ``late``: about the time waited means it
        was computing; about zero that it slept, hung, or the machine did not run it."""
        recent = late[-last:] if last else late
        cpus = [x.controller_cpu_s for x in recent]
        if recent and all(c is not None for c in cpus):
            waited = sum(x.budget_s for x in recent)
            used = sum(c for c in cpus if c is not None)
            message += (
                f"; while waiting for {'that answer' if len(recent) == 1 else 'those answers'} "
                f"({waited:.3f} s) the controller used {used:.3f} s of CPU"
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
        runner.close()
    return outcome


# ------------------------------------------------------------------------------------------
# Parallel jobs


def split_blocks(items: Sequence[RoboTrajectory], jobs: int) -> list[list[RoboTrajectory]]:
    """``jobs`` contiguous blocks of near-equal size, in order (the first ones one larger)."""
    jobs = max(1, min(jobs, len(items)))
    size, extra = divmod(len(items), jobs)
    blocks, start = [], 0
    for j in range(jobs):
        end = start + size + (1 if j < extra else 0)
        blocks.append(list(items[start:end]))
        start = end
    return blocks


def job_entry(
    job: int,
    trajectories: list[RoboTrajectory],
    *,
    emit: Callable[[Any], None],
    should_stop: Callable[[], bool],
    **kwargs: Any,
) -> None:
    """Entry point of a job's worker process: report each trajectory, then the outcome."""
    spec = kwargs.get("spec")
    if isinstance(spec, LaunchSpec) and spec.cpuset is not None:
        os.sched_setaffinity(0, {int(c) for c in spec.cpuset.split(",")})
    outcome = run_job(
        job,
        trajectories,
        on_trajectory=lambda run: emit(("trajectory", run.file)),
        should_stop=should_stop,
        **kwargs,
    )
    emit(("outcome", outcome))


def run_trajectories(
    track: RoboTrack,
    trajectories: Sequence[RoboTrajectory],
    *,
    runner_config: RunnerConfig,
    spec: LaunchSpec,
    budgets: Budgets,
    jobs: int = 1,
    episode_factory: EpisodeFactory | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    pin_cpus: bool = True,
) -> HarnessOutcome:
    """Run ``trajectories`` (file order) on ``jobs`` controllers; the outcome has every result."""
    stop_requested = should_stop or (lambda: False)
    blocks = split_blocks(trajectories, jobs)
    total = len(trajectories)
    order = {t.file: i for i, t in enumerate(trajectories)}
    done = 0

    def tick(_name: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    shares = [budgets.total_for(total) * len(block) / total for block in blocks]
    common: dict[str, Any] = {
        "track": track,
        "runner_config": runner_config,
        "budgets": budgets,
        "episode_factory": episode_factory,
    }
    if len(blocks) == 1:
        outcomes = [
            run_job(
                0,
                blocks[0],
                spec=spec,
                total_budget_s=shares[0],
                on_trajectory=lambda run: tick(run.file),
                should_stop=stop_requested,
                **common,
            )
        ]
    else:
        outcomes = _run_parallel(blocks, shares, spec, common, tick, stop_requested, pin_cpus)
    runs = sorted((run for o in outcomes for run in o.runs), key=lambda r: order[r.file])
    failures = [o.failure for o in outcomes if o.failure is not None]
    failure = None
    if failures:
        real = [f for f in failures if f.rule != "cancelled"] or failures
        failure = min(
            real,
            key=lambda f: (order.get(f.trajectory or "", -1), f.step if f.step is not None else -1),
        )
    return HarnessOutcome(runs=runs, failure=failure, jobs=sorted(outcomes, key=lambda o: o.job))


def _run_parallel(
    blocks: list[list[RoboTrajectory]],
    shares: list[float],
    spec: LaunchSpec,
    common: dict[str, Any],
    tick: Callable[[str], None],
    should_stop: Callable[[], bool],
    pin_cpus: bool,
) -> list[JobOutcome]:
    processes: list[JobProcess] = []
    outcomes: dict[int, JobOutcome] = {}
    try:
        for job, (block, share) in enumerate(zip(blocks, shares, strict=True)):
            job_spec = _job_spec(spec, job, len(blocks), pin_cpus)
            kwargs = {**common, "spec": job_spec, "total_budget_s": share}
            processes.append(JobProcess(job_entry, job, block, **kwargs))
        cancelled = False

        def stop_after(job: int) -> None:
            # Jobs with earlier trajectories run on: the failure reported is then the earliest
            # in file order, the one a single job would have met first.
            for later in processes[job + 1 :]:
                later.stop()

        while len(outcomes) < len(processes):
            if not cancelled and should_stop():
                cancelled = True
                stop_after(-1)
            for job, (kind, payload) in events(processes, timeout=0.1):
                if kind == "trajectory":
                    tick(payload)
                    continue
                outcomes[job] = payload
                if payload.failure is not None:
                    stop_after(job)
            for job, proc in enumerate(processes):
                if job not in outcomes and proc.finished:
                    outcomes[job] = JobOutcome(
                        job,
                        failure=HarnessFailure(
                            Verdict.PLATFORM_ERROR,
                            "worker_process_died",
                            f"the harness process of job {job} ended without a result "
                            f"(exit {proc.proc.poll()})",
                        ),
                    )
                    stop_after(job)
    finally:
        for proc in processes:
            proc.close()
    return [outcomes[j] for j in sorted(outcomes)]


def _job_spec(spec: LaunchSpec, job: int, jobs: int, pin: bool) -> LaunchSpec:
    """The spec of job ``job``: pinned, with its harness process, to one CPU when there are at
    least as many CPUs as jobs (request and answer then hand over on one core, no migrations)."""
    cpus = sorted(os.sched_getaffinity(0))
    cpuset = str(cpus[job]) if pin and jobs <= len(cpus) else None
    return dataclasses.replace(spec, job=job, cpuset=cpuset)

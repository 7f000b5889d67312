"""A worker: claims evaluations, runs the evaluate step with a heartbeat, records the outcome.

The same class serves every queue mode: the embedded executor's processes call :meth:`Worker.run`
(poll + wake-ups), the Celery task of ``lbd worker`` calls :meth:`Worker.process` with the
evaluation id it was sent (:mod:`server.queue.celery_worker`). Evaluation happens outside any
database transaction; a heartbeat thread renews the lease and writes progress, and tells the
evaluation to stop if the lease was lost (taken by the janitor, or the evaluation cancelled).

Leases are short (``lease_seconds``, a few heartbeats), so that the janitor gives a dead worker's
evaluation to another within seconds. A worker whose renewals do not reach the database in time
(it stalled, or the database did not answer) must not race the worker the janitor may now hand
its evaluation to: the moment its lease would lapse by its own clock, :meth:`Worker.process`'s
evaluation is told to stop, a renewal still in flight is rolled back instead of extending the
lease, and the stopped evaluation is left to the janitor (nothing recorded), which requeues it
once the lease has lapsed in the database too.

The submission's bytes come from the local file cache, else from the database (where the accept
transaction stored them), so a worker needs no file system shared with the API. An evaluation
this worker hands back to the queue (shutdown, a retried platform error) is dispatched again
through ``dispatcher`` when one is given; the janitor would find it anyway, later.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import socket
import threading
import time
import traceback
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from sandbox.verdicts import Verdict
from server.db.base import utcnow
from server.db.engine import Database
from server.db.hooks import after_commit
from server.db.models import Competition, Evaluation, Phase, Submission, Track, WorkerRecord
from server.evaluation.bundles import local_bundle_path
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import Outcome
from server.plots import stored as stored_plots
from server.queue import clock, leases, plot_process, recording
from server.queue.capabilities import Capabilities
from server.queue.dispatch import Dispatcher
from server.queue.leases import Claim
from server.queue.recording import Recorded
from server.settings import Settings
from server.storage import db_blobs
from server.storage.blobs import BlobStore
from simulators import blas

log = logging.getLogger(__name__)

ProgressFn = Callable[[int, int], None]
StopFn = Callable[[], bool]
EvaluateFn = Callable[[EvaluationJob, ProgressFn, StopFn], Outcome]


def default_worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _default_evaluate(job: EvaluationJob, progress: ProgressFn, should_stop: StopFn) -> Outcome:
    from server.evaluation.run import evaluate

    return evaluate(job, progress=progress, should_stop=should_stop)


class _LapsedError(Exception):
    """A renewal committed too late to count: roll it back rather than extend the lease."""


@dataclasses.dataclass
class _Current:
    claim: Claim
    lost: threading.Event
    progress: tuple[int, int] | None = None
    #: ``time.monotonic()`` at which the lease lapses unless renewed first: the last renewal
    #: that committed (or the claim), from when it was sent, plus ``lease_seconds``; never later
    #: than the expiry the database holds
    lapses_at: float = math.inf
    #: set once the lease lapsed by this clock: the evaluation stops and nothing is recorded
    lapsed: bool = False

    def lapse_if_due(self, now: float) -> bool:
        """True (and the lease given up) once ``now`` is past :attr:`lapses_at`."""
        if not self.lapsed and now >= self.lapses_at:
            self.lapsed = True
            log.warning(
                "lease of evaluation %s lapsed: no renewal reached the database in time; "
                "stopping the evaluation (the janitor gives it to another worker)",
                self.claim.evaluation_id,
            )
        if self.lapsed:
            self.lost.set()
        return self.lapsed


class Worker:
    def __init__(
        self,
        db: Database,
        settings: Settings,
        capabilities: Capabilities,
        *,
        worker_id: str | None = None,
        evaluate: EvaluateFn = _default_evaluate,
        blobs: BlobStore | None = None,
        dispatcher: Dispatcher | None = None,
        tracks: tuple[str, ...] | None = None,
        plots: plot_process.PlotProcess | None = None,
    ) -> None:
        self.db = db
        #: draws each result's page plots in a child process: never on the heartbeat's lock
        self.plots = plots if plots is not None else plot_process.shared()
        self.dispatcher = dispatcher
        #: what this worker claims: what it can run, possibly narrowed by the operator
        self.tracks = tuple(t for t in (tracks or capabilities.tracks) if t in capabilities.tracks)
        self.settings = settings
        self.capabilities = capabilities
        self.worker_id = worker_id or default_worker_id()
        self.evaluate = evaluate
        self.blobs = blobs or BlobStore(settings.data_dir / "blobs")
        self.stopping = threading.Event()
        self._current: _Current | None = None
        self._heart: threading.Thread | None = None
        self._heart_stop = threading.Event()
        self._next_beat = 0.0  # time.monotonic() of the heartbeat thread's next beat

    @property
    def current_evaluation_id(self) -> int | None:
        current = self._current
        return current.claim.evaluation_id if current is not None else None

    # ---------------------------------------------------------------- registration, heartbeat

    def start(self) -> None:
        """Register and start heartbeating; call once per process before :meth:`process`.

        Refuses (:class:`~simulators.blas.BlasPinError`) on a process whose BLAS does not run
        the pinned kernel: its scores would differ from every other worker's."""
        blas.check()
        clock.warn_if_skewed(self.db, self.settings.lease_seconds, f"worker {self.worker_id}")
        self.warm_up()
        self.register()
        self.start_heartbeat()

    def warm_up(self) -> None:
        """Import what evaluating needs before claiming anything.

        A first evaluation that imported the evaluators (a second or two of CPU, ``sandbox``
        and ``scipy`` for ROBO) on a host loaded several times over took seven seconds to do it,
        during which its heartbeat thread got too little of the interpreter to renew the lease:
        the lease lapsed and the evaluation was taken away from a healthy worker.
        """
        import server.evaluation.run  # noqa: F401

        self.plots.start()

        if "robo" in self.tracks:
            import sandbox.evaluate

            if self.capabilities.robo_runner == "docker":
                import sandbox.runners.docker
            elif self.capabilities.robo_runner == "local":
                import sandbox.runners.local  # noqa: F401

    def stop(self) -> None:
        self.stopping.set()
        self.stop_heartbeat()
        self.unregister()

    def register(self) -> None:
        now = utcnow()
        with self.db.write() as session:
            record = session.get(WorkerRecord, self.worker_id)
            if record is None:
                record = WorkerRecord(id=self.worker_id, host=socket.gethostname(), pid=os.getpid())
                session.add(record)
            record.started_at = now
            record.heartbeat_at = now
            record.stopped_at = None
            record.capabilities = {**self.capabilities.as_dict(), "tracks": list(self.tracks)}
            record.current_evaluation_id = None

    def start_heartbeat(self) -> None:
        self._heart_stop.clear()
        self._next_beat = time.monotonic() + self.settings.heartbeat_seconds
        self._heart = threading.Thread(
            target=self._heartbeat_loop, name="lbd-heartbeat", daemon=True
        )
        self._heart.start()

    def stop_heartbeat(self) -> None:
        self._heart_stop.set()
        if self._heart is not None:
            self._heart.join(timeout=10)

    def unregister(self) -> None:
        with self.db.write() as session:
            session.execute(
                update(WorkerRecord)
                .where(WorkerRecord.id == self.worker_id)
                .values(stopped_at=utcnow(), current_evaluation_id=None)
            )

    def beat(self) -> None:
        """One heartbeat: the lease of the current evaluation (if any), and the worker row.

        In that order, the order in which recording a result locks them (the evaluation, then
        the worker's ``evaluations_done``): the other order deadlocked on PostgreSQL when a
        heartbeat met the recording transaction of the evaluation it renews.

        A renewal that would commit after the lease lapsed by this process's clock (the
        database was slow to answer, the process stalled) is rolled back: the evaluation has been
        told to stop, and the janitor may already be giving it to another worker.
        """
        current = self._current
        sent = time.monotonic()
        now = utcnow()
        renewed = False
        try:
            with self.db.write() as session:
                if current is not None and not current.lost.is_set():
                    renewed = leases.renew(
                        session, self.settings, current.claim, now=now, progress=current.progress
                    )
                    if not renewed:
                        log.warning("lease of evaluation %s lost", current.claim.evaluation_id)
                        current.lost.set()
                session.execute(
                    update(WorkerRecord)
                    .where(WorkerRecord.id == self.worker_id)
                    .values(
                        heartbeat_at=now,
                        current_evaluation_id=current.claim.evaluation_id if current else None,
                    )
                )
                if renewed and current is not None and current.lapse_if_due(time.monotonic()):
                    raise _LapsedError
        except _LapsedError:
            return
        if renewed and current is not None:
            took = time.monotonic() - sent
            gap = sent - (current.lapses_at - self.settings.lease_seconds)
            current.lapses_at = sent + self.settings.lease_seconds
            if gap > self.settings.lease_seconds / 2 or took > self.settings.lease_seconds / 4:
                log.warning(
                    "lease of evaluation %s renewed %.1f s after the previous renewal, in a "
                    "round trip of %.1f s (heartbeat every %.1f s, the lease lapses after %.1f s)",
                    current.claim.evaluation_id,
                    gap,
                    took,
                    self.settings.heartbeat_seconds,
                    self.settings.lease_seconds,
                )

    def _heartbeat_loop(self) -> None:
        """Beat every ``heartbeat_seconds`` from the start of one beat to the next, so that a slow
        round trip to the database does not also delay the renewal after it by a whole interval
        (a beat that took longer than the interval is followed by the next at once)."""
        interval = self.settings.heartbeat_seconds
        while not self._heart_stop.wait(max(0.0, self._next_beat - time.monotonic())):
            self._next_beat = time.monotonic() + interval
            try:
                self.beat()
            except Exception:
                log.exception("heartbeat failed")

    # ---------------------------------------------------------------- one evaluation

    def _blob(self, session: Session, sha256: str) -> Path:
        """The local path of a submission's bytes, fetched from the database when not cached."""
        path = self.blobs.path(sha256)
        if self.blobs.verified(sha256):
            return path
        data = db_blobs.load(session, sha256)
        if data is not None:
            self.blobs.put(data, durable=False)
        return path  # missing bytes: the evaluator reports a platform error (retried)

    def _job(self, claim: Claim) -> EvaluationJob:
        with self.db.read() as session:
            evaluation, submission, phase, track, competition = session.execute(
                select(Evaluation, Submission, Phase, Track, Competition)
                .join(Submission, Evaluation.submission_id == Submission.id)
                .join(Phase, Evaluation.phase_id == Phase.id)
                .join(Track, Phase.track_id == Track.id)
                .join(Competition, Track.competition_id == Competition.id)
                .where(Evaluation.id == claim.evaluation_id)
            ).one()
            return EvaluationJob(
                evaluation_id=evaluation.id,
                submission_id=submission.id,
                track=track.name,
                phase=phase.name,
                filename=submission.filename,
                sha256=submission.sha256,
                blob_path=self._blob(session, submission.sha256),
                bundle_path=local_bundle_path(
                    competition.bundle_path,
                    competition.bundle_checksum,
                    self.settings.resolved_bundle_path(),
                ),
                bundle_checksum=competition.bundle_checksum,
                evaluator_version=evaluation.evaluator_version,
                budgets=dict(phase.budgets),
                limits=dict(phase.limits),
                runner=self.capabilities.robo_runner if track.name == "robo" else None,
                jobs=self.settings.robo_jobs,
                keep_curves=self.settings.keep_curves,
                log_tail_bytes=self.settings.log_tail_bytes,
                robo_limits=self.settings.robo_limits().as_dict() if track.name == "robo" else {},
                image_allowlist=self.settings.image_allowlist() if track.name == "robo" else None,
                robo_runtime=self.settings.robo_runtime if track.name == "robo" else None,
                cores=self.settings.core_plan() if track.name == "robo" else None,
                worker_id=self.worker_id,
                attempt=claim.attempt,
            )

    def process(self, evaluation_id: int | None = None) -> Recorded | None:
        """Claim (``evaluation_id`` or the next queued row), evaluate and record; None if idle."""
        sent = time.monotonic()
        claimed_at = utcnow()
        with self.db.write() as session:
            claim = leases.claim(
                session,
                self.settings,
                worker_id=self.worker_id,
                tracks=self.tracks,
                now=claimed_at,
                evaluation_id=evaluation_id,
            )
        if claim is None:
            return None
        current = _Current(
            claim=claim, lost=threading.Event(), lapses_at=sent + self.settings.lease_seconds
        )
        self._current = current
        started = time.monotonic()
        try:
            job = self._job(claim)

            def progress(done: int, total: int) -> None:
                current.progress = (int(done), int(total))

            def should_stop() -> bool:
                # the lease is judged here too: the heartbeat thread may be stuck in the database
                return (
                    current.lost.is_set()
                    or self.stopping.is_set()
                    or current.lapse_if_due(time.monotonic())
                )

            try:
                outcome = self.evaluate(job, progress, should_stop)
            except Exception as exc:
                log.exception("evaluation %s crashed the evaluator", claim.evaluation_id)
                outcome = Outcome.platform_error(
                    f"evaluator crashed: {type(exc).__name__}: {exc}",
                    traceback=traceback.format_exc(limit=8)[-4000:],
                )
            # the page's plots, drawn once, in the plot process: matplotlib's C code holds the
            # interpreter lock for long stretches, which starved the heartbeat thread here
            outcome = stored_plots.attach(
                outcome,
                job,
                lambda j, items: self.plots.render(j, items, should_stop=should_stop),
            )
            finished_at = utcnow()
            outcome = self._with_provenance(outcome, job, claimed_at, finished_at, started)
            if current.lapsed and outcome.verdict is Verdict.PLATFORM_ERROR:
                # stopped because the lease lapsed: the janitor requeues it (lease_expired)
                log.info("evaluation %s left to the janitor (lease lapsed)", claim.evaluation_id)
                return Recorded.DISCARDED
            with self.db.write() as session:
                if self.stopping.is_set() and outcome.verdict is Verdict.PLATFORM_ERROR:
                    if leases.release(
                        session, self.settings, claim, now=finished_at, why="shutdown"
                    ):
                        self._dispatch_after_commit(session, claim)
                    return Recorded.REQUEUED
                result = recording.record(
                    session,
                    self.settings,
                    claim,
                    outcome,
                    now=finished_at,
                    progress=current.progress,
                )
                if result is Recorded.REQUEUED:
                    self._dispatch_after_commit(session, claim)
                if result is Recorded.RECORDED:
                    session.execute(
                        update(WorkerRecord)
                        .where(WorkerRecord.id == self.worker_id)
                        .values(evaluations_done=WorkerRecord.evaluations_done + 1)
                    )
            log.info("evaluation %s: %s (%s)", claim.evaluation_id, result, outcome.verdict)
            return result
        finally:
            self._current = None

    def _dispatch_after_commit(self, session: Session, claim: Claim) -> None:
        dispatcher = self.dispatcher
        if dispatcher is not None:
            eid, track = claim.evaluation_id, claim.track
            after_commit(session, lambda: dispatcher.dispatch([eid], track))

    def _with_provenance(
        self,
        outcome: Outcome,
        job: EvaluationJob,
        claimed_at: datetime,
        finished_at: datetime,
        started: float,
    ) -> Outcome:
        provenance = {
            "submission_sha256": job.sha256,
            "evaluator_version": job.evaluator_version,
            "bundle_checksum": job.bundle_checksum,
            "budgets": job.budgets,
            "limits": job.limits,
            "runner": job.runner,
            **outcome.provenance,
            "numerics": blas.provenance(),
            "worker_id": self.worker_id,
            "timings": {
                "claimed_at": claimed_at.isoformat(),
                "finished_at": finished_at.isoformat(),
                "seconds": round(time.monotonic() - started, 6),
            },
        }
        return dataclasses.replace(outcome, provenance=provenance)

    # ---------------------------------------------------------------- the loop

    def run(self, wait: Callable[[float], None], *, keep_going: Callable[[], bool]) -> None:
        """Process evaluations until ``keep_going()`` is False; ``wait(timeout)`` idles."""
        while keep_going() and not self.stopping.is_set():
            try:
                did = self.process()
            except Exception:
                log.exception("worker loop error")
                did = None
                time.sleep(1.0)
            if did is None:
                wait(self.settings.poll_seconds)

"""The worker's lease while a result's plots are drawn: drawing holds the interpreter lock for long
stretches (matplotlib's C code), and a heartbeat thread in the same process renews only between
them, so the lease lapsed (a 0.51 s margin was seen on a 6 s lease). The plots are drawn in a
child process (:mod:`server.queue.plot_process`): however long a draw holds its lock, every
renewal reaches the database within the heartbeat interval.

The lock is held here by big-integer products (one C call each, over a second, the lock held
throughout). The control test runs the same hold in the worker's own process and shows that it
does starve the heartbeat: the renewals' gap exceeds the lease.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from typing import Any

import pytest
from conftest import CHEM_ONLY, ChemFiles, accepted
from fastapi.testclient import TestClient
from plot_hold import HOLD_SECONDS, failing_render, hold_the_interpreter_lock, slow_render
from sqlalchemy import func, select

from sandbox.verdicts import Verdict
from server.db.engine import Database
from server.db.models import Evaluation, PlotImage
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import Outcome, SystemOutcome
from server.queue import leases
from server.queue.plot_process import PlotProcess, PlotProcessError
from server.queue.recording import Recorded
from server.queue.worker import Worker
from server.settings import Settings


@pytest.fixture
def short(settings: Settings) -> Settings:
    return settings.model_copy(update={"lease_seconds": 3.0, "heartbeat_seconds": 0.5})


@pytest.fixture
def renewals(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    """``time.monotonic()`` of the claim and of every renewal that reached the database."""
    times: list[float] = []
    claim, renew = leases.claim, leases.renew

    def claiming(*args: Any, **kwargs: Any) -> Any:
        got = claim(*args, **kwargs)
        if got is not None:
            times.append(time.monotonic())
        return got

    def renewing(*args: Any, **kwargs: Any) -> bool:
        ok = renew(*args, **kwargs)
        if ok:
            times.append(time.monotonic())
        return ok

    monkeypatch.setattr(leases, "claim", claiming)
    monkeypatch.setattr(leases, "renew", renewing)
    return times


def longest_gap(times: list[float], until: float) -> float:
    marks = [*times, until]
    return max(b - a for a, b in itertools.pairwise(marks))


@pytest.fixture
def queued_upload(
    client: TestClient,
    competition: dict[tuple[str, str], int],
    make_user: Callable[..., str],
    chem_files: ChemFiles,
) -> int:
    token = make_user("drawn", "Drawers")
    submission: dict[str, Any] = accepted(
        client, token, competition[("chem", "validation")], chem_files.ajoo
    )
    return int(submission["id"])


def process_one(worker: Worker) -> tuple[Recorded | None, float]:
    worker.register()
    worker.start_heartbeat()
    try:
        result = worker.process()
    finally:
        worker.stop_heartbeat()
    return result, time.monotonic()


def test_a_long_lock_holding_draw_no_longer_lets_the_lease_lapse(
    db: Database, short: Settings, renewals: list[float], queued_upload: int
) -> None:
    plots = PlotProcess(render=slow_render)
    plots.start()
    try:
        worker = Worker(db, short, CHEM_ONLY, worker_id="drawer", plots=plots)
        result, finished = process_one(worker)
    finally:
        plots.close()
    assert result is Recorded.RECORDED
    gap = longest_gap(renewals, finished)
    assert gap < short.lease_seconds, f"{gap:.2f} s between renewals: the lease lapsed"
    assert len(renewals) >= HOLD_SECONDS / short.heartbeat_seconds / 2  # it kept beating
    with db.read() as session:
        evaluation = session.scalars(
            select(Evaluation).where(Evaluation.submission_id == queued_upload)
        ).one()
        stored = session.scalar(
            select(func.count()).where(PlotImage.evaluation_id == evaluation.id)
        )
    assert evaluation.verdict == Verdict.SCORED
    assert stored, "the plots drawn in the child process were not stored"
    assert evaluation.provenance["plots"]["rendered"] == stored


def test_control_the_same_hold_in_the_workers_process_starves_its_heartbeat(
    db: Database, short: Settings, renewals: list[float], queued_upload: int
) -> None:
    def holding(job: EvaluationJob, progress: Any, should_stop: Any) -> Outcome:
        # each product alone outlasts the lease: the heartbeat cannot renew in between
        hold_the_interpreter_lock(HOLD_SECONDS, each=short.lease_seconds + 0.5)
        return Outcome(
            verdict=Verdict.SCORED, score=0.5, systems=(SystemOutcome("system_01", 0.5),)
        )

    worker = Worker(db, short, CHEM_ONLY, worker_id="holder", evaluate=holding)
    _, finished = process_one(worker)
    assert longest_gap(renewals, finished) > short.lease_seconds


def test_a_draw_that_fails_in_the_child_loses_the_plots_not_the_result(
    db: Database, short: Settings, queued_upload: int
) -> None:
    plots = PlotProcess(render=failing_render)
    try:
        worker = Worker(db, short, CHEM_ONLY, worker_id="drawer", plots=plots)
        result, _ = process_one(worker)
        assert result is Recorded.RECORDED
        with db.read() as session:
            evaluation = session.scalars(
                select(Evaluation).where(Evaluation.submission_id == queued_upload)
            ).one()
            stored = session.scalar(
                select(func.count()).where(PlotImage.evaluation_id == evaluation.id)
            )
        assert evaluation.verdict == Verdict.SCORED
        assert stored == 0  # drawn on their first request instead
        # the child survived its failure and draws the next result's plots
        assert plots._proc is not None
        assert plots._proc.is_alive()
    finally:
        plots.close()


def test_a_draw_is_abandoned_when_the_evaluation_must_stop() -> None:
    """The lease was lost (or the worker stops) during a long draw: the wait ends within a
    poll, the child is killed, and the next draw gets a new one."""
    plots = PlotProcess(render=slow_render)
    try:
        plots.start()
        first = plots._proc
        assert first is not None
        asked_from = time.monotonic() + 0.5
        started = time.monotonic()
        with pytest.raises(PlotProcessError, match="abandoned"):
            plots.render(_job(), (), should_stop=lambda: time.monotonic() > asked_from)
        assert time.monotonic() - started < HOLD_SECONDS  # it did not wait for the draw
        assert not first.is_alive()
        plots.start()
        assert plots._proc is not None
        assert plots._proc.is_alive()
        assert plots._proc is not first
    finally:
        plots.close()


def _job() -> EvaluationJob:
    from pathlib import Path

    return EvaluationJob(
        evaluation_id=1, submission_id=1, track="chem", phase="validation", filename="s.csv",
        sha256="0" * 64, blob_path=Path("/nonexistent"), bundle_path=Path("/nonexistent"),
        bundle_checksum="", evaluator_version="test",
    )  # fmt: skip

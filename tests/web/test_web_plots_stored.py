"""The plots a page shows are drawn by the worker and stored with the result; what it records for
them (answer times, submitted controls) is what the plots read; and a result whose plots are not
stored still gets them, drawn on request, without ever costing the participant the result."""

from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from conftest import AJOO, Site, csrf_of, valid_page
from PIL import Image

from leaderboard.plots.robo import trajectory_figure
from sandbox.verdicts import Verdict
from server.db.models import Evaluation, PlotImage
from server.evaluation import run, series
from server.plots import data as plot_data
from server.queue import plot_process
from simulators.bundle import default_bundle_path, load_bundle
from simulators.chem.submission import parse_submission


def upload(client, phase: str = "chem/validation") -> int:  # type: ignore[no-untyped-def]
    response = client.post(
        "/me/submissions",
        data={"csrf": csrf_of(client.get("/me").text), "phase": phase},
        files={"file": ("ajoo.csv", AJOO.read_bytes(), "text/csv")},
    )
    assert response.status_code == 303
    return int(response.headers["location"].rsplit("/", 1)[1])


def images_of(client, page: str) -> list[tuple[int, int]]:  # type: ignore[no-untyped-def]
    sizes = []
    for url in re.findall(r'<img class="plot" src="([^"]+)"', page):
        response = client.get(url.replace("&amp;", "&"))
        assert response.status_code == 200, url
        sizes.append(Image.open(io.BytesIO(response.content)).size)
    return sizes


def test_a_result_whose_plots_failed_is_recorded_and_drawn_on_request(
    site: Site, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args: object, **kwargs: object) -> tuple[object, ...]:
        raise RuntimeError("matplotlib fell over")

    # the worker draws in its plot process (server.queue.plot_process): it fails there
    monkeypatch.setattr(plot_process.PlotProcess, "render", broken)
    alice = site.client("alice")
    sid = upload(alice)
    assert site.run_queue() == 1
    with site.ctx.db.read() as session:
        evaluation = session.query(Evaluation).one()
        assert evaluation.verdict == Verdict.SCORED.value  # the result is never lost to a plot
        assert session.query(PlotImage).count() == 0
    monkeypatch.undo()
    page = valid_page(alice.get(f"/submissions/{sid}"))
    assert 'id="score">0.0841<' in page
    assert len(images_of(alice, page)) == 2 + 6  # drawn on request instead


def test_a_rerun_s_copied_results_get_their_plots_on_request(site: Site) -> None:
    alice, bob, olga = site.client("alice"), site.client("bob"), site.client("olga")
    first = upload(alice)
    upload(bob)
    site.run_queue()
    page = valid_page(olga.get(f"/submissions/{first}"))
    olga.post(f"/organizer/submissions/{first}/rerun", data={"csrf": csrf_of(page)})
    site.run_queue()
    sets = valid_page(olga.get("/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"))
    new = re.findall(r'name="result_set" value="(\d+)"', sets)
    assert len(new) == 1
    olga.post(
        "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets/promote",
        data={"csrf": csrf_of(sets), "result_set": new[0]},
    )
    # bob's result was copied into the promoted set (no images of its own); alice's rerun drew its
    with site.ctx.db.read() as session:
        by_submission = {
            e.submission_id: session.query(PlotImage).filter_by(evaluation_id=e.id).count()
            for e in session.query(Evaluation).filter_by(result_set_id=int(new[0]))
        }
    assert sorted(by_submission.values()) == [0, 8]
    bob_sid = next(s for s, n in by_submission.items() if n == 0)
    bob_page = valid_page(bob.get(f"/submissions/{bob_sid}"))
    assert len(images_of(bob, bob_page)) == 2 + 6


def test_chem_items_record_the_controls_submitted(site: Site) -> None:
    sid = upload(site.client("alice"))
    site.run_queue()
    bundle = load_bundle(default_bundle_path())
    parsed = parse_submission(AJOO.read_bytes(), bundle.chem, filename="ajoo.csv")
    row_of = {inst.id: i for i, inst in enumerate(bundle.chem.instances)}
    with site.recorded_items(sid) as rows:
        for row in rows[::50]:
            trace = plot_data.chem_trace(bundle, row, with_curve=False)
            assert trace.u is not None
            np.testing.assert_array_equal(trace.u, parsed.controls[row_of[row.item]])


@dataclass
class Late:
    step: int


@dataclass
class Run:
    file: str
    wait_s: np.ndarray
    late_steps: list[Late] = field(default_factory=list)


@dataclass
class SplitRun(Run):
    """A run from a harness that splits each answer into the controller's and the platform's."""

    own_s: np.ndarray | None = None
    platform_s: np.ndarray | None = None


@dataclass
class Trajectory:
    file: str
    system: str
    positions: np.ndarray
    controls: np.ndarray
    loss: float = 1.0

    def as_dict(self) -> dict[str, Any]:
        return {"file": self.file, "system": self.system, "loss": self.loss}


@dataclass
class Result:
    trajectories: list[Trajectory]
    runs: list[Run]
    verdict: str = "scored"
    score: float = 1.0


def test_robo_items_record_each_step_s_answer_time_and_the_late_steps() -> None:
    bundle = load_bundle(default_bundle_path())
    wait = np.linspace(0.001, 0.002, 200)
    wait[42] = 0.08
    result = Result(
        [Trajectory("a_000.csv", "a", np.zeros((201, 2)), np.zeros((200, 2)))],
        [Run("a_000.csv", wait, [Late(42)])],
    )
    outcome = run.robo_outcome(result, bundle, keep_curves=True, log_tail_bytes=100)
    (item,) = outcome.items
    assert item.series is not None
    arrays = series.decode(item.series)
    np.testing.assert_allclose(arrays["answer_ms"], wait * 1e3)
    np.testing.assert_array_equal(arrays["late"], [42])
    assert "own_ms" not in arrays
    assert "platform_ms" not in arrays
    timing = plot_data.step_timings(arrays, (0.08, 16.0))
    assert timing is not None
    np.testing.assert_allclose(timing.answer_s, wait)
    assert timing.late == (42,)
    assert not timing.split  # the controller/platform split is drawn once it is recorded
    # results recorded in seconds are read too
    legacy = plot_data.step_timings({"answer_s": wait, "late": np.array([42.0])}, (0.08, 16.0))
    assert legacy is not None
    np.testing.assert_array_equal(legacy.answer_s, wait)


def test_robo_items_record_the_controller_and_platform_split_when_the_harness_measures_it() -> None:
    bundle = load_bundle(default_bundle_path())
    wait = np.linspace(0.001, 0.002, 200)
    own, platform = wait * 0.7, wait * 0.3
    trajectory = bundle.robo.trajectories[0]
    file = f"{trajectory.key}.csv"
    result = Result(
        [Trajectory(file, trajectory.system, np.zeros((201, 2)), np.zeros((200, 2)))],
        [SplitRun(file, wait, [], own_s=own, platform_s=platform)],
    )
    (item,) = run.robo_outcome(result, bundle, keep_curves=True, log_tail_bytes=100).items
    assert item.series is not None
    arrays = series.decode(item.series)
    np.testing.assert_allclose(arrays["own_ms"], own * 1e3)
    np.testing.assert_allclose(arrays["platform_ms"], platform * 1e3)
    split = plot_data.step_timings(arrays, (0.08, 16.0))
    assert split is not None
    assert split.split
    assert split.controller_s is not None
    assert split.platform_s is not None
    np.testing.assert_allclose(split.controller_s, own)
    np.testing.assert_allclose(split.platform_s, platform)
    # and the trajectory's answer-time panel draws the split beside the answer time
    answers = trajectory_figure(plot_data.robo_trace(bundle, item)).axes[-1]
    lines = {line.get_label(): line for line in answers.lines}
    assert {"answer time", "controller's own", "platform"} <= set(lines)
    np.testing.assert_allclose(lines["controller's own"].get_ydata(), own * 1e3)

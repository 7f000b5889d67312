"""ROBO pages from a recorded ROBO result: per-kind board columns, the per-system table, the
thumbnail grid and the worst trajectories' plots, and the verdict with where it happened.

The result is recorded through the real worker and recording path; only the evaluate step is
replaced by realized paths computed here (target plus a known offset, zero or constant controls),
because running controllers is the sandbox's business and not what these tests are about.
"""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
from conftest import Site, csrf_of, valid_page
from PIL import Image

from leaderboard.plots.robo import control_effort, tracking_error
from sandbox.verdicts import Verdict
from server.db.models import PlotImage
from server.evaluation import series
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import ItemOutcome, Outcome, SystemOutcome
from server.plots import data as plot_data
from server.queue.capabilities import Capabilities
from server.queue.worker import Worker
from simulators.bundle import KIND_NICKNAMES, default_bundle_path, load_bundle

CONTROLLER = b"class controller:\n    def __init__(self, system, d_control):\n        self.p = d_control\n    def get_input(self, state, position, target):\n        return [0.0] * self.p\n"
N_TRAJECTORIES = 6


def robo_outcome(job: EvaluationJob, progress, should_stop) -> Outcome:  # type: ignore[no-untyped-def]
    bundle = load_bundle(job.bundle_path)
    chosen = bundle.robo.trajectories_for(job.phase)[:N_TRAJECTORIES]  # type: ignore[arg-type]
    progress(0, len(chosen))
    items = []
    for i, t in enumerate(chosen):
        p = bundle.robo.system(t.system).control_dim
        positions = t.target + 0.01 * i
        controls = np.full((bundle.robo.n_steps, p), 0.1 * i)
        answer = np.full(bundle.robo.n_steps, 0.0005 * (i + 1))
        late = [17] if i == 2 else []
        answer[late] = 0.08
        items.append(
            ItemOutcome(
                item=t.key,
                system=t.system,
                score=float(1 + 10 * i),
                terms={"loss": 1 + 10 * i, "dev": 0.01 * i, "ctrl": 0.1 * i},
                series=series.encode(
                    {
                        "positions": positions,
                        "controls": controls,
                        "answer_ms": answer * 1e3,
                        "late": late,
                    }
                ),
            )
        )
        progress(i + 1, len(chosen))
    systems = sorted({t.system for t in chosen})
    kinds = {KIND_NICKNAMES[bundle.robo.system(s).kind] for s in systems}
    return Outcome(
        verdict=Verdict.SCORED,
        score=float(np.mean([it.score for it in items])),
        summary={"kinds": dict.fromkeys(kinds, 2.5)},
        systems=tuple(
            SystemOutcome(
                system=s,
                kind=KIND_NICKNAMES[bundle.robo.system(s).kind],
                score=float(np.mean([it.score for it in items if it.system == s])),
                terms={"loss": 1.0, "dev": 0.5, "ctrl": 0.25, "n_trajectories": 2},
            )
            for s in systems
        ),
        items=tuple(items),
        log_tail="controller says <hello>\n",
    )


def timeout_outcome(job: EvaluationJob, progress, should_stop) -> Outcome:  # type: ignore[no-untyped-def]
    progress(3, 240)
    return Outcome(
        verdict=Verdict.TIMEOUT,
        message="no answer within the 0.088 s budget",
        location={"trajectory": "great-bipedal-bumblebee_000", "step": 17},
        log_tail="Traceback (most recent call last):\n  <frame>\n",
    )


def robo_worker(site: Site, evaluate) -> Worker:  # type: ignore[no-untyped-def]
    worker = Worker(
        site.ctx.db,
        site.settings,
        Capabilities("local", "tests: the evaluate step is replaced"),
        worker_id="robo-test-worker",
        evaluate=evaluate,
    )
    worker.register()
    return worker


def upload_controller(client) -> int:  # type: ignore[no-untyped-def]
    csrf = csrf_of(client.get("/me").text)
    response = client.post(
        "/me/tracks/robo/phases/validation/submissions",
        data={"csrf": csrf},
        files={"file": ("controller.py", CONTROLLER, "text/x-python")},
    )
    assert response.status_code == 303, response.text[:3000]
    return int(response.headers["location"].rsplit("/", 1)[1])


def test_robo_result_pages(site: Site, monkeypatch: pytest.MonkeyPatch) -> None:
    alice = site.client("alice")
    sid = upload_controller(alice)
    worker = robo_worker(site, robo_outcome)
    assert worker.process() is not None
    # the worker drew the page's plots when it recorded the result; no page view draws one
    with site.ctx.db.read() as session:
        stored = session.query(PlotImage.kind, PlotImage.item).order_by(PlotImage.id).all()
    assert [k for k, _ in stored] == ["grid", "timing", "trajectory", "trajectory", "trajectory"]

    def no_drawing(*args: object, **kwargs: object) -> bytes:
        raise AssertionError("a page view drew a figure")

    monkeypatch.setattr(plot_data, "render", no_drawing)

    bundle = load_bundle(default_bundle_path())
    chosen = bundle.robo.trajectories_for("validation")[:N_TRAJECTORIES]
    page = valid_page(alice.get(f"/submissions/{sid}"))
    assert 'id="verdict">scored<' in page
    assert 'id="score">26.000<' in page  # mean of 1, 11, ..., 51 at 3 decimals
    assert "controller says &lt;hello&gt;" in page
    plots = re.findall(
        r'<img class="plot" src="([^"]+)" alt="[^"]+" width="(\d+)" height="(\d+)"', page
    )
    assert len(plots) == 2 + 3  # the grid, the answer times and the three worst trajectories
    worst = [t.key for t in chosen][::-1][:3]
    assert [u for u, _, _ in plots[:2]] == [
        f"/submissions/{sid}/plots/grid.png",
        f"/submissions/{sid}/plots/timing.png",
    ]
    assert [u for u, _, _ in plots[2:]] == [
        f"/submissions/{sid}/plots/trajectory.png?item={k}" for k in worst
    ]
    assert [k for _, k in stored[2:]] == worst
    for url, width, height in plots:
        response = alice.get(url)
        assert response.status_code == 200
        image = Image.open(io.BytesIO(response.content))
        assert image.size == (2 * int(width), 2 * int(height))  # drawn at twice the page size
    monkeypatch.undo()
    # what the plots draw is what was recorded, against the bundle's target
    with site.recorded_items(sid) as rows:
        traces = {r.item: plot_data.robo_trace(bundle, r) for r in rows}
    assert sorted(traces) == sorted(t.key for t in chosen)
    for i, t in enumerate(chosen):
        trace = traces[t.key]
        np.testing.assert_array_equal(trace.target, t.target)
        np.testing.assert_allclose(trace.positions, t.target + 0.01 * i)
        np.testing.assert_allclose(tracking_error(trace), np.hypot(0.01 * i, 0.01 * i))
        p = bundle.robo.system(t.system).control_dim
        np.testing.assert_allclose(control_effort(trace), 0.1 * i * np.sqrt(p))
        assert trace.loss == 1 + 10 * i
        assert trace.timing is not None
        np.testing.assert_allclose(trace.timing.answer_s[:3], 0.0005 * (i + 1))
        assert trace.timing.late == ((17,) if i == 2 else ())
        assert trace.timing.step_budget_s == 0.08  # the phase's budget
    # the picker lists every trajectory, worst first, and shows the one chosen
    options = re.findall(r'<option value="([^"]+)"', page)
    assert options == worst + [t.key for t in chosen][::-1][3:]
    picked = valid_page(alice.get(f"/submissions/{sid}", params={"trajectory": chosen[0].key}))
    shown = re.findall(r'<img class="plot" src="([^"]+)"', picked)
    assert shown[2:] == [f"/submissions/{sid}/plots/trajectory.png?item={chosen[0].key}"]
    assert len(shown) == 3  # the two plots of every trajectory and the one picked

    board = valid_page(site.client().get("/c/lbd2021/tracks/robo/phases/validation"))
    for label in ("Bumblebee", "Beetle", "Butterfly"):
        assert f">{label}</th>" in board
    row = re.search(r"<tr><td>1</td>.*?</tr>", board)
    assert row is not None
    cells = re.findall(r'<td class="num">([^<]*)</td>', row.group(0))
    kinds = {KIND_NICKNAMES[bundle.robo.system(t.system).kind] for t in chosen}
    expected = ["26.000"] + [
        "2.500" if nick in kinds else "—" for nick in ("bumblebee", "beetle", "butterfly")
    ]
    assert cells[:4] == expected


def test_robo_failure_shows_verdict_where_and_log(site: Site) -> None:
    alice = site.client("alice")
    sid = upload_controller(alice)
    assert robo_worker(site, timeout_outcome).process() is not None
    page = valid_page(alice.get(f"/submissions/{sid}"))
    assert 'id="verdict">timeout<' in page
    assert 'id="verdict-where">trajectory great-bipedal-bumblebee_000, step 17<' in page
    assert "no answer within the 0.088 s budget" in page
    assert "&lt;frame&gt;" in page
    assert 'class="plot"' not in page  # nothing was recorded per trajectory
    olga = site.client("olga")
    status = valid_page(olga.get("/organizer"))
    assert '<th scope="row">timeout</th><td class="num">1</td>' in status

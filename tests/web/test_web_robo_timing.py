"""A ROBO submission's timing on its page and in its recorded series (issue 16, item 5).

The evaluate step is a real sandbox evaluation (the corpus's tracking controller, two
trajectories, the local runner) translated by the worker's own ``robo_outcome``: what the page
and the series show is what the harness measured.
"""

from __future__ import annotations

import re
from pathlib import Path

from conftest import Site, valid_page
from test_web_robo_pages import robo_worker, upload_controller

from sandbox.evaluate import evaluate_robo
from server.evaluation import series
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import Outcome
from server.evaluation.run import ROBO_STEP_TIMES, robo_outcome
from simulators.bundle import load_bundle

TRACKING = Path(__file__).resolve().parents[1] / "corpus" / "robo" / "tracking"


def measured(job: EvaluationJob, progress, should_stop) -> Outcome:  # type: ignore[no-untyped-def]
    bundle = load_bundle(job.bundle_path)
    files = [t.file for t in bundle.robo.trajectories_for(job.phase)][:2]  # type: ignore[arg-type]
    evaluation = evaluate_robo(
        bundle, TRACKING, job.phase, runner="local", jobs=1, trajectories=files,  # type: ignore[arg-type]
        progress=progress, should_stop=should_stop,
    )  # fmt: skip
    return robo_outcome(evaluation, bundle, keep_curves=True, log_tail_bytes=4096)


def test_page_and_series_show_own_and_platform_time(site: Site) -> None:
    bundle = load_bundle(site.settings.resolved_bundle_path())
    files = [t.file for t in bundle.robo.trajectories_for("validation")][:2]
    alice = site.client("alice")
    sid = upload_controller(alice)
    assert robo_worker(site, measured).process() is not None
    page = valid_page(alice.get(f"/submissions/{sid}"))
    assert 'id="verdict">scored<' in page, page[:2000]
    summary = re.search(r'<table id="timing">.*?</table>', page, re.S)
    per_trajectory = re.search(r'<table id="timing-per-trajectory".*?</table>', page, re.S)
    assert summary is not None
    assert per_trajectory is not None
    row = r"<tr><th scope=\"row\">([^<]+)</th>(.*?)</tr>"
    rows = re.findall(row, summary.group(0), re.S) + re.findall(row, per_trajectory.group(0), re.S)
    assert [label for label, _ in rows] == ["all steps", *(f.removesuffix(".csv") for f in files)]
    for _, cells in rows:
        values = re.findall(r'<td class="num">([^<]*)</td>', cells)
        assert len(values) == 3 + 3 + 3 + 1
        own_p50, own_p99, own_max = (float(v) for v in values[:3])
        assert 0 < own_p50 <= own_p99 <= own_max
        assert values[6:] == ["0", "0", "0", "0"]  # no late step, no rerun
    assert "platform time is not charged" in page
    # the page shows the table to the team only, like provenance
    assert 'id="timing"' not in site.client().get(f"/submissions/{sid}").text
    # per step, the recorded series carry what the page's timing plot draws
    with site.recorded_items(sid) as items:
        assert len(items) == 2
        for item in items:
            assert item.series is not None
            arrays = series.decode(item.series)
            for name in ROBO_STEP_TIMES:
                assert arrays[name].shape == (200,), name
            assert (arrays["own_ms"] > 0).all()
            assert (arrays["platform_ms"] >= 0).all()
            assert (arrays["platform_ms"] <= arrays["answer_ms"]).all()

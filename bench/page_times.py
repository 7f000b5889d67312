"""Server time of every page on a cold cache, plots included (target: under 300 ms each), against
the same pages with their plots drawn on the page view, in the same run.

Builds a competition the way `lbd serve` does (SQLite, migrations, the 2021 bundle), with the
real worker recording every result (so it draws and stores the page's plots, as in production):

* CHEM validation: Ajoo's prize-winning file and two scaled copies (three teams), through the
  real CHEM evaluator;
* ROBO validation: a result of all 240 trajectories, recorded through the real worker and its
  recording path with realized paths, controls and per-step answer times of the shapes the
  sandbox records (the evaluate step is replaced: running controllers is not what is timed), and a
  team whose only submission failed;
* beside lbd2021, a small generated edition (``lbd bundle new``'s recipe, seed 12) with one CHEM
  result, so ``/`` is the list of competitions and /me and /organizer span two of them.

Then, for each page as its viewer opens it, a *cold* request: a new app (no board kept) and an
empty plot file cache, the page GET and the GET of every image it shows, timed in-process through
the app's test client (server time: routing, database reads, rendering, files; no network; the
process itself is warm: imports done, the bundle loaded, as in a running server). The
baseline is the same with the stored images deleted, so the images are drawn on the request (what
every first view did before). Minimum of ``--repeat`` cold runs; the median is printed too.

Also printed: the worker's time (wall and CPU) to draw the page's plots of one CHEM and one ROBO
result, paid once, when the result is recorded.

Run: ``.venv/bin/python bench/page_times.py [--repeat 5]``. Ends with ``name: value`` lines.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# isort: off
import simulators  # noqa: F401  (the BLAS pin: before numpy loads)

# isort: on
import numpy as np
from fastapi.testclient import TestClient

from sandbox.verdicts import Verdict
from server.app import create_app
from server.boards import figures
from server.bootstrap import load_competition, open_database
from server.context import ServiceContext
from server.db.models import Evaluation, PlotImage, Role
from server.evaluation import series
from server.evaluation.job import EvaluationJob
from server.evaluation.outcome import ItemOutcome, Outcome, SystemOutcome
from server.plots import stored as stored_plots
from server.queue.capabilities import Capabilities
from server.queue.worker import Worker
from server.services import accounts
from server.services.audit import SYSTEM
from server.services.competition_setup import add_competition, verified_bundle
from server.settings import Settings
from simulators.bundle import KIND_NICKNAMES, default_bundle_path, load_bundle
from simulators.editions.generate import EditionOptions, new_edition

REPO = Path(__file__).resolve().parents[1]
AJOO = REPO / "bundles" / "lbd2021" / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv"
CONTROLLER = b"class controller:\n    def __init__(self, s, p):\n        self.p = p\n    def get_input(self, a, b, c):\n        return [0.0] * self.p\n"
TARGET_MS = 300.0
EDITION = EditionOptions(
    seed=12, chem_systems=2, robots=3, chem_instances=4, chem_training=1, robo_training=1,
    title="Edition twelve",
)  # fmt: skip


def scaled(factor: float) -> bytes:
    lines = AJOO.read_text().splitlines()
    header = lines[0].split(",")
    u = [i for i, name in enumerate(header) if re.fullmatch(r"U\d", name)]
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        out.append(
            ",".join(repr(float(c) * factor) if i in u and c else c for i, c in enumerate(cells))
        )
    return ("\n".join(out) + "\n").encode()


def robo_result(job: EvaluationJob, progress: Callable[[int, int], None], stop: object) -> Outcome:
    """240 trajectories with the arrays the sandbox records (paths near the target, controls,
    per-step answer times of a fast controller with a few late steps, split into the
    controller's own time and the platform's as a harness that measures the split records it)."""
    bundle = load_bundle(job.bundle_path)
    chosen = bundle.robo.trajectories_for(job.phase)  # type: ignore[arg-type]
    rng = np.random.default_rng(1)
    items = []
    for i, t in enumerate(chosen):
        p = bundle.robo.system(t.system).control_dim
        positions = t.target + rng.normal(0, 0.002 + 0.02 * (i % 17 == 0), t.target.shape)
        controls = rng.normal(0, 0.05, (bundle.robo.n_steps, p))
        answer = rng.lognormal(np.log(0.0003), 0.3, bundle.robo.n_steps)
        late = [int(rng.integers(1, 200))] if i % 40 == 0 else []
        answer[late] = 0.08
        own = answer * rng.uniform(0.5, 0.9, answer.shape)
        loss = float(1 + 99 * (i % 17 == 0) * rng.uniform())
        items.append(
            ItemOutcome(
                t.key,
                t.system,
                loss,
                {"loss": loss, "dev": 0.01, "ctrl": 0.1},
                series.encode(
                    {
                        "positions": positions,
                        "controls": controls,
                        "answer_ms": answer * 1e3,
                        "own_ms": own * 1e3,
                        "platform_ms": (answer - own) * 1e3,
                        "late": late,
                    }
                ),
            )
        )
    progress(len(items), len(items))
    systems = sorted({t.system for t in chosen})
    return Outcome(
        verdict=Verdict.SCORED,
        score=float(np.mean([it.score for it in items])),  # type: ignore[misc]
        summary={
            "kinds": {KIND_NICKNAMES[k]: 3.0 for k in ("Prismatic2", "Rotational2", "Rotational3")}
        },
        systems=tuple(
            SystemOutcome(s, 3.0, KIND_NICKNAMES[bundle.robo.system(s).kind], {"loss": 3.0})
            for s in systems
        ),
        items=tuple(items),
        log_tail="ok\n",
    )


def failed_result(
    job: EvaluationJob, progress: Callable[[int, int], None], stop: object
) -> Outcome:
    return Outcome(
        verdict=Verdict.RUNTIME_ERROR,
        message="controller_exited: the controller exited with code 1",
        location={"trajectory": "great-devious-beetle_000", "step": 3},
        log_tail="Traceback (most recent call last):\nValueError: bug\n",
    )


def upload(client: TestClient, phase: str, data: bytes, name: str) -> int:
    csrf = re.search(r'name="csrf" value="([0-9a-f]{64})"', client.get("/me").text)
    assert csrf
    response = client.post(
        "/me/submissions",
        data={"csrf": csrf.group(1), "phase": phase},
        files={"file": (name, data, "application/octet-stream")},
    )
    assert response.status_code == 303, response.text[:500]
    return int(response.headers["location"].rsplit("/", 1)[1])


class Site:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.settings = Settings(
            data_dir=root / "data", database_url=f"sqlite:///{root / 'lbd.sqlite3'}", workers=0
        )
        self.settings.data_dir.mkdir(parents=True)
        self.db = open_database(self.settings)
        load_competition(self.db, self.settings)
        self.tokens: dict[str, str] = {}
        with self.db.write() as session:
            for name, role, team in (
                ("olga", Role.ORGANIZER, None),
                ("ana", Role.PARTICIPANT, "reactive"),
                ("bo", Role.PARTICIPANT, "bobcats"),
                ("cy", Role.PARTICIPANT, "cyclists"),
                ("di", Role.PARTICIPANT, "dynamo"),
            ):
                _, self.tokens[name] = accounts.create_user(session, name, role, team, SYSTEM)
        self.ctx = ServiceContext.build(self.settings, db=self.db)

    def client(self, who: str | None) -> TestClient:
        client = TestClient(create_app(self.settings, context=self.ctx), follow_redirects=False)
        if who is not None:
            assert client.post("/sign-in", data={"token": self.tokens[who]}).status_code == 303
        return client

    def worker(self, evaluate: Any = None, runner: str | None = None) -> Worker:
        kwargs = {"evaluate": evaluate} if evaluate is not None else {}
        worker = Worker(self.db, self.settings, Capabilities(runner, "bench"), worker_id="bench", **kwargs)  # type: ignore[arg-type]  # fmt: skip
        worker.register()
        return worker


def populate(site: Site) -> dict[str, Any]:
    ana, bo, cy, di = (site.client(w) for w in ("ana", "bo", "cy", "di"))
    chem = upload(ana, "chem/validation", AJOO.read_bytes(), "ajoo.csv")
    upload(bo, "chem/validation", scaled(0.5), "half.csv")
    upload(cy, "chem/validation", scaled(0.1), "tenth.csv")
    upload(ana, "chem/final", AJOO.read_bytes(), "ajoo.csv")
    chem_worker = site.worker()
    while chem_worker.process() is not None:
        pass
    robo = upload(ana, "robo/validation", CONTROLLER, "controller.py")
    assert site.worker(robo_result, "local").process() is not None
    failed = upload(di, "robo/validation", CONTROLLER, "controller.py")
    assert site.worker(failed_result, "local").process() is not None
    with site.db.read() as session:  # the worker drew and stored the pages' plots
        drawn = {
            sid: session.query(PlotImage)
            .join(Evaluation, PlotImage.evaluation_id == Evaluation.id)
            .filter(Evaluation.submission_id == sid)
            .count()
            for sid in (chem, robo)
        }
        assert drawn == {chem: 8, robo: 5}, drawn
        stored_kib = {
            track: sum(
                len(data)
                for (data,) in session.query(PlotImage.data)
                .join(Evaluation, PlotImage.evaluation_id == Evaluation.id)
                .filter(Evaluation.submission_id == sid)
            )
            / 1024
            for track, sid in (("chem", chem), ("robo", robo))
        }
    edition = new_edition(site.root / "edition", load_bundle(default_bundle_path()), EDITION)
    with site.db.write() as session:
        competition, _ = add_competition(session, verified_bundle(edition.root), SYSTEM)
        phase_id = next(
            p.id
            for t in competition.tracks
            if t.name == "chem"
            for p in t.phases
            if p.name == "validation"
        )
    lines = (edition.root / "chem" / "starter_kit" / "submission_template.csv").read_text()
    header, *rows = lines.splitlines()
    u = [i for i, name in enumerate(header.split(",")) if re.fullmatch(r"U\d", name)]
    zeros = [",".join("0" if i in u else c for i, c in enumerate(r.split(","))) for r in rows]
    upload(bo, str(phase_id), ("\n".join([header, *zeros]) + "\n").encode(), "zeros.csv")
    while chem_worker.process() is not None:
        pass
    return {
        "chem": chem,
        "robo": robo,
        "failed": failed,
        "stored_kib": stored_kib,
        "edition": edition.name,
    }


def worker_render(site: Site, submission_id: int, repeat: int) -> tuple[float, float]:
    """(wall s, CPU s), best of ``repeat``, of drawing a recorded result's page plots as the worker
    does (``server.plots.stored.render_page_set`` on its items; the CHEM zero control is kept
    per process, as in a worker)."""
    from types import SimpleNamespace

    from server.web import queries

    with site.db.read() as session:
        submission = queries.submission_with_context(session, submission_id)
        assert submission is not None
        evaluation = queries.evaluation_for(session, submission, organizer=True)
        assert evaluation is not None
        items = queries.item_results(session, evaluation.id, with_series=True)
        comp = submission.phase.track.competition
        job = SimpleNamespace(
            evaluation_id=evaluation.id,
            track=submission.phase.track.name,
            phase=submission.phase.name,
            budgets=dict(submission.phase.budgets),
            bundle_path=site.ctx.settings.resolved_bundle_path(),
            bundle_checksum=comp.bundle_checksum,
        )
        best = (float("inf"), float("inf"))
        for _ in range(repeat):
            wall, cpu = time.perf_counter(), time.process_time()
            plots = stored_plots.render_page_set(job, items)  # type: ignore[arg-type]
            best = min(best, (time.perf_counter() - wall, time.process_time() - cpu))
        assert plots
    return best


def pages_of(ids: dict[str, Any]) -> dict[str, tuple[str | None, str]]:
    return {
        "competitions": (None, "/"),
        "overview": (None, "/c/lbd2021/"),
        "overview edition": (None, f"/c/{ids['edition']}/"),
        "board CHEM": ("ana", "/c/lbd2021/tracks/chem/phases/validation"),
        "board ROBO": ("ana", "/c/lbd2021/tracks/robo/phases/validation"),
        "board hidden": ("ana", "/c/lbd2021/tracks/chem/phases/final"),
        "submission CHEM": ("ana", f"/submissions/{ids['chem']}"),
        "submission ROBO": ("ana", f"/submissions/{ids['robo']}"),
        "submission failed": ("di", f"/submissions/{ids['failed']}"),
        "me": ("ana", "/me"),
        "sign-in": (None, "/sign-in"),
        "organizer": ("olga", "/organizer"),
        "organizer lbd2021": ("olga", "/c/lbd2021/organizer"),
        "result sets": ("olga", "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets"),
    }


def cold_view(site: Site, who: str | None, path: str) -> tuple[float, float, float, int]:
    """(page ms, page + images ms, their CPU ms, images) of one view with every server cache
    empty."""
    shutil.rmtree(site.settings.data_dir / "plots", ignore_errors=True)
    with site.db.engine.connect() as connection:
        figures.store_for(connection).forget()  # the board service's figures, too
    client = site.client(who)  # a new app: no board kept
    # the app built and its thread pool started, as in a running server (a plain-def route)
    assert client.get("/static/lbd.css").status_code == 200
    cpu = time.process_time()
    started = time.perf_counter()
    response = client.get(path)
    page_done = time.perf_counter()
    assert response.status_code == 200, (path, response.status_code)
    images = re.findall(r'<img class="plot" src="([^"]+)"', response.text)
    for url in images:
        image = client.get(url.replace("&amp;", "&"))
        assert image.status_code == 200, url
    done = time.perf_counter()
    cpu_ms = (time.process_time() - cpu) * 1e3
    client.close()
    return (page_done - started) * 1e3, (done - started) * 1e3, cpu_ms, len(images)


def measure(site: Site, pages: dict[str, tuple[str | None, str]], repeat: int) -> dict[str, Any]:
    out = {}
    for name, (who, path) in pages.items():
        runs = [cold_view(site, who, path) for _ in range(repeat)]
        totals = [r[1] for r in runs]
        out[name] = {
            "page_ms": min(r[0] for r in runs),
            "total_ms": min(totals),
            "median_ms": statistics.median(totals),
            "cpu_ms": min(r[2] for r in runs),
            "images": runs[0][3],
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="lbd-page-times-"))
    try:
        site = Site(root)
        ids = populate(site)
        pages = pages_of(ids)
        for who, path in pages.values():  # warm the process (imports, bundle), not the caches
            cold_view(site, who, path)
        stored = measure(site, pages, args.repeat)
        with site.db.write() as session:
            session.query(PlotImage).delete()
        drawn = measure(site, pages, max(1, args.repeat // 2))
        load = os.getloadavg()[0]
        print(f"server time per page, cold caches, plots included; {args.repeat} runs")
        print(f"load average {load:.2f} on {os.cpu_count()} cores")
        print(
            "                      images    page   page+images (median)    CPU"
            "   drawn on the view (CPU)"
        )
        for name in pages:
            s, d = stored[name], drawn[name]
            print(
                f"  {name:19s} {s['images']:5d} {s['page_ms']:7.1f} ms {s['total_ms']:8.1f} ms "
                f"({s['median_ms']:7.1f}) {s['cpu_ms']:7.1f} ms {d['total_ms']:10.1f} ms "
                f"({d['cpu_ms']:.1f})"
            )
        worst = max(stored.values(), key=lambda v: v["total_ms"])["total_ms"]
        worst_drawn = max(drawn.values(), key=lambda v: v["total_ms"])["total_ms"]
        render = {
            track: worker_render(site, ids[track], max(1, args.repeat // 2))
            for track in ("chem", "robo")
        }
        print(
            "worker, drawing a result's page plots (once, when it is recorded): "
            + ", ".join(
                f"{track.upper()} {wall:.2f} s (CPU {cpu:.2f} s)"
                for track, (wall, cpu) in render.items()
            )
        )
        for name, values in stored.items():
            key = name.replace(" ", "_").replace("-", "_").lower()
            print(f"{key}_ms: {values['total_ms']:.1f}")
        slowest_cpu = max(v["cpu_ms"] for v in stored.values())
        print(f"slowest_page_cpu_ms: {slowest_cpu:.1f}")
        print(f"slowest_page_ms: {worst:.1f}")
        print(f"slowest_page_drawn_on_view_ms: {worst_drawn:.1f}")
        print(f"speedup_slowest: {worst_drawn / worst:.1f}")
        print(f"target_met: {worst < TARGET_MS}")
        for track, (wall, cpu) in render.items():
            print(f"worker_plots_{track}_s: {wall:.2f}")
            print(f"worker_plots_{track}_cpu_s: {cpu:.2f}")
            print(f"stored_plots_{track}_kib: {ids['stored_kib'][track]:.0f}")
        print(f"load_average: {load:.2f}")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()

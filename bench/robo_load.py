"""Benchmark: the same ROBO submissions quiet and under load must score the same (issue 16).

Controllers (``tests/corpus/robo``, through ``evaluate_robo`` exactly as a worker runs them, in
Docker, on the first ``--trajectories`` trajectories of the final phase):

* ``tracking``: our model-based controller (computed torque through the Jacobian), ~0.2 ms/step;
* ``burn60``: the same answers after burning 60 ms of CPU per step (under the 80 ms budget);
* ``zero``: the zero controller (``zero_bare``), which must never time out;
* ``busy120``: the same answers after 120 ms of CPU per step (over budget): it must get its late
  steps and its verdict (``timeout``), loaded as quiet.

Conditions, each with ``--jobs 1`` and ``--jobs 2``: ``quiet`` (nothing of ours beside it);
``stress`` (``stress-ng --cpu 6 --vm 1 --vm-bytes 1G --io 1`` running beside it); ``neighbours``
(hostile submissions of the corpus evaluated beside it, one after another, on the same host:
fork bomb, thread bomb, memory hog, stdout flood, background-CPU burner). Then the hostile corpus
itself (those five, and the timeout cases) under stress, against the verdicts its manifest
expects.

Printed per run: score, late steps charged (by cause), own and platform time per step (p99, ms),
wall time. Ends with ``name: value`` lines:

* ``score_delta_under_load``: the largest |loaded - quiet| score difference over every controller
  and condition (exactly 0: bit-identical);
* ``platform_late_steps_charged``: late steps of the within-budget controllers under load, plus any
  late step anywhere whose cause is the platform (must be 0);
* ``verdicts_changed_under_load``: loaded runs (busy120 included) and corpus cases whose verdict,
  rule or place differ from the quiet run or the manifest (must be 0);
* ``loaded_wall_ratio``: wall time loaded over quiet, summed over all runs.

Run: ``.venv/bin/python bench/robo_load.py`` (root, a Docker engine, ``lbd runner build``,
``stress-ng``; about 15 minutes on 2 cores). Exit status 1 when a check fails.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
# the checkout first (its packages, not the namespace folders of tests/), tests/ for the helpers
sys.path[:0] = [str(REPO)]
sys.path.append(str(REPO / "tests"))

from support.robo_controllers import CORPUS, burning_tracker  # noqa: E402

import simulators  # noqa: E402,F401  the BLAS pin, before numpy
from sandbox.budgets import Budgets  # noqa: E402
from sandbox.evaluate import RoboEvaluation, evaluate_robo  # noqa: E402
from sandbox.runners.base import ResourceLimits  # noqa: E402
from simulators.bundle import Bundle, default_bundle_path, load_bundle  # noqa: E402

STRESS = ["stress-ng", "--cpu", "6", "--vm", "1", "--vm-bytes", "1G", "--io", "1"]
NEIGHBOURS = ("fork_bomb", "thread_bomb", "memory_hog", "stdout_flood", "background_cpu")
CORPUS_UNDER_LOAD = (*NEIGHBOURS, "busy_loop", "sleep_per_step", "ignore_sigterm", "zero_2021")
WITHIN_BUDGET = ("tracking", "burn60", "zero")


@dataclass
class Run:
    controller: str
    condition: str
    jobs: int
    evaluation: RoboEvaluation
    seconds: float

    @property
    def where(self) -> tuple[Any, ...]:
        ev = self.evaluation
        loc = ev.location
        return (
            str(ev.verdict),
            ev.reason,
            loc.trajectory if loc else None,
            loc.step if loc else None,
        )

    def line(self) -> str:
        ev = self.evaluation
        step = ev.provenance.get("step_timing", {})
        own = step.get("own_ms", {}).get("p99", float("nan"))
        platform = step.get("platform_ms", {}).get("p99", float("nan"))
        causes = ev.provenance.get("late_by_cause", {})
        score = "-" if ev.score is None else repr(ev.score)
        return (
            f"  {self.controller:<8} jobs {self.jobs} {self.condition:<10} {ev.verdict}"
            f"{'/' + ev.reason if ev.reason else ''} score {score} late {ev.late_steps} "
            f"{causes} own p99 {own:.2f} ms platform p99 {platform:.2f} ms "
            f"reruns {len(ev.provenance.get('reruns', []))} wall {self.seconds:.1f} s"
        )


def evaluate(
    bundle: Bundle, path: Path, files: list[str], jobs: int
) -> tuple[RoboEvaluation, float]:
    started = time.perf_counter()
    ev = evaluate_robo(bundle, path, "final", runner="docker", jobs=jobs, trajectories=files)
    return ev, time.perf_counter() - started


# ------------------------------------------------------------------------------ load


@contextlib.contextmanager
def stress() -> Iterator[None]:
    proc = subprocess.Popen(STRESS, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    time.sleep(2)  # its workers started
    try:
        yield
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, 9)
        proc.wait()


def case_settings(manifest: dict[str, Any], case: dict[str, Any], bundle: Bundle) -> dict[str, Any]:
    defaults = manifest["defaults"]
    budgets = Budgets.from_track(bundle.robo, **{**defaults["budgets"], **case.get("budgets", {})})
    limits = ResourceLimits(**{**defaults["limits"], **case.get("limits", {})})
    files = [t.file for t in bundle.robo.trajectories_for(defaults["phase"])][
        : defaults["trajectories"]
    ]
    return {"budgets": budgets, "limits": limits, "trajectories": files, "phase": defaults["phase"]}


def run_case(name: str) -> dict[str, Any]:
    """One corpus case as the corpus tests run it; its verdict against the manifest's."""
    bundle = load_bundle(default_bundle_path())
    manifest = json.loads((CORPUS / "manifest.json").read_text())
    case = next(c for c in manifest["cases"] if c["name"] == name)
    settings = case_settings(manifest, case, bundle)
    files = settings["trajectories"]
    ev = evaluate_robo(
        bundle, CORPUS / name, settings["phase"], runner="docker", jobs=1,
        budgets=settings["budgets"], limits=settings["limits"], trajectories=files,
    )  # fmt: skip
    loc = ev.location
    got = {
        "verdict": str(ev.verdict),
        "reason": ev.reason,
        "trajectory": files.index(loc.trajectory) if loc and loc.trajectory in files else None,
        "step": loc.step if loc else None,
    }
    wanted = {"verdict": case["verdict"], "reason": case.get("reason")}
    for key in ("trajectory", "step"):
        if key in case:
            wanted[key] = case[key]
    ok = all(got[k] == v for k, v in wanted.items())
    return {"case": name, "ok": ok, "got": got, "wanted": wanted}


class Neighbours:
    """Hostile corpus submissions evaluated one after another, each in a process of its own,
    beside the measured run (they take their cores from the same allocator)."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.results: list[dict[str, Any]] = []
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        i = 0
        while not self.stop.is_set():
            name = NEIGHBOURS[i % len(NEIGHBOURS)]
            i += 1
            proc = subprocess.run(
                [sys.executable, __file__, "--case", name], capture_output=True, text=True,
                check=False, cwd=REPO,
            )  # fmt: skip
            lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
            self.results.append(
                json.loads(lines[-1])
                if lines
                else {"case": name, "ok": False, "got": proc.stderr[-500:]}
            )

    def __enter__(self) -> Neighbours:
        self.thread.start()
        time.sleep(3)  # the first neighbour is up
        return self

    def __exit__(self, *_: object) -> None:
        self.stop.set()
        self.thread.join()


# ------------------------------------------------------------------------------ main


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trajectories", type=int, default=4, help="of the final phase")
    parser.add_argument("--case", help=argparse.SUPPRESS)  # a neighbour process
    args = parser.parse_args()
    if args.case:
        print(json.dumps(run_case(args.case)))
        return 0
    if shutil.which("stress-ng") is None:
        print("stress-ng is not installed (apt-get install stress-ng)", file=sys.stderr)
        return 1
    bundle = load_bundle(default_bundle_path())
    files = [t.file for t in bundle.robo.trajectories_for("final")][: args.trajectories]
    scratch = Path(tempfile.mkdtemp(prefix="lbd-robo-load-"))
    controllers = {
        "tracking": CORPUS / "tracking",
        "burn60": burning_tracker(scratch / "burn60", 60),
        "zero": CORPUS / "zero_bare",
        "busy120": burning_tracker(scratch / "busy120", 120),
    }
    print(f"load average before: {os.getloadavg()[0]:.2f}; {len(files)} trajectories; "
          f"{os.cpu_count()} cpus")  # fmt: skip
    runs: list[Run] = []
    neighbour_results: list[dict[str, Any]] = []
    try:
        for condition in ("quiet", "stress", "neighbours"):
            for jobs in (1, 2):
                if condition == "stress":
                    load: Any = stress()
                elif condition == "neighbours":
                    load = Neighbours()
                else:
                    load = contextlib.nullcontext()
                with load as active:
                    for name, path in controllers.items():
                        ev, seconds = evaluate(bundle, path, files, jobs)
                        run = Run(name, condition, jobs, ev, seconds)
                        runs.append(run)
                        print(run.line(), flush=True)
                        if name in WITHIN_BUDGET:  # none may be late: say why if one is
                            for traj in ev.runs:
                                for late in traj.late_steps:
                                    print(f"    LATE {traj.file} {late.as_dict()}", flush=True)
                if isinstance(active, Neighbours):
                    neighbour_results += active.results
        print("hostile corpus under stress:")
        corpus: list[dict[str, Any]] = []
        with stress():
            for name in CORPUS_UNDER_LOAD:
                result = run_case(name)
                corpus.append(result)
                print(
                    f"  {name:<16} {'ok' if result['ok'] else 'CHANGED'} {result['got']}",
                    flush=True,
                )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print(f"neighbour evaluations beside the measured runs: {len(neighbour_results)}, verdicts as "
          f"expected: {sum(r['ok'] for r in neighbour_results)}")  # fmt: skip
    quiet = {(r.controller, r.jobs): r for r in runs if r.condition == "quiet"}
    loaded = [r for r in runs if r.condition != "quiet"]
    deltas = []
    platform_late = 0
    changed = 0
    for r in loaded:
        base = quiet[(r.controller, r.jobs)]
        if r.where != base.where:
            changed += 1
            print(f"CHANGED: {r.controller} jobs {r.jobs} {r.condition}: {r.where} != {base.where}")
        if r.evaluation.score is not None and base.evaluation.score is not None:
            deltas.append(abs(r.evaluation.score - base.evaluation.score))
        elif r.evaluation.score != base.evaluation.score:
            deltas.append(float("inf"))
        if r.controller in WITHIN_BUDGET:
            platform_late += r.evaluation.late_steps
        elif r.evaluation.late_steps != base.evaluation.late_steps:
            print(f"late steps of {r.controller} jobs {r.jobs} {r.condition}: "
                  f"{r.evaluation.late_steps} != {base.evaluation.late_steps} quiet")  # fmt: skip
    for r in runs:
        platform_late += r.evaluation.provenance.get("late_by_cause", {}).get("platform", 0)
        if r.controller in WITHIN_BUDGET and r.condition == "quiet":
            platform_late += r.evaluation.late_steps  # quiet too: none may be late
    changed += sum(not c["ok"] for c in corpus) + sum(not c["ok"] for c in neighbour_results)
    quiet_s = sum(quiet[(r.controller, r.jobs)].seconds for r in loaded)
    loaded_s = sum(r.seconds for r in loaded)
    p99 = max(
        (r.evaluation.provenance.get("step_timing", {}).get("platform_ms", {}).get("p99", 0.0)
         for r in loaded),
        default=0.0,
    )  # fmt: skip
    delta = max(deltas, default=0.0)
    print(f"platform_p99_ms_max: {p99:.2f}")
    print(f"wall_quiet_seconds: {quiet_s:.1f}")
    print(f"wall_loaded_seconds: {loaded_s:.1f}")
    print(f"score_delta_under_load: {delta:g}")
    print(f"platform_late_steps_charged: {platform_late}")
    print(f"verdicts_changed_under_load: {changed}")
    print(f"loaded_wall_ratio: {loaded_s / quiet_s:.3f}")
    return 0 if delta == 0 and platform_late == 0 and changed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

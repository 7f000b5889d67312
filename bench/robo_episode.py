"""Benchmark: a whole ROBO phase through the sandbox, Docker with 2 jobs versus local with 1 job.

Workload: the zero controller (``tests/corpus/robo/zero_bare``, a bare ``controller.py`` served by
our wrapper) over the final phase, 240 trajectories x 200 steps, through ``evaluate_robo`` exactly
as the worker runs a submission: unpack, container start (hardened, one per job), the 2021 wire
protocol over ``ipc://``, the trusted simulator stepping in the worker, scoring. Run once with the
Docker runner and ``--jobs 2`` (the figure) and once with the local runner and ``--jobs 1`` (the
baseline), in the same process, one after the other. Both must score 100.000 (exit status 1 if not).

Per-step harness overhead: the wall time of each step on the worker's side, from encoding the
request to the end of the simulation step (round trip + decode + simulation). The zero controller
does no computing beyond parsing the request and building its reply (a few tens of microseconds,
included), so this is what the harness costs per step; p50/p99 over all 48,000 steps of the Docker
run are the closing figures (the local run's are printed too).

Run: ``.venv/bin/python bench/robo_episode.py`` (needs a Docker engine and ``lbd runner build``).
Ends with ``name: value`` lines.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from sandbox.evaluate import RoboEvaluation, evaluate_robo
from simulators.bundle import default_bundle_path, load_bundle

REPO = Path(__file__).resolve().parent.parent
ZERO = REPO / "tests" / "corpus" / "robo" / "zero_bare"


def run(runner: str, jobs: int) -> tuple[float, RoboEvaluation]:
    bundle = load_bundle(default_bundle_path())
    assert bundle.robo.trajectories  # parse it before the clock starts (a worker keeps it loaded)
    started = time.perf_counter()
    evaluation = evaluate_robo(bundle, ZERO, "final", runner=runner, jobs=jobs)
    return time.perf_counter() - started, evaluation


def step_ms(evaluation: RoboEvaluation) -> tuple[float, float, float, float]:
    steps = np.concatenate([r.step_s for r in evaluation.runs]) * 1e3
    waits = np.concatenate([r.wait_s for r in evaluation.runs]) * 1e3
    return (
        float(np.percentile(steps, 50)),
        float(np.percentile(steps, 99)),
        float(np.percentile(waits, 50)),
        float(np.percentile(waits, 99)),
    )


def report(name: str, seconds: float, evaluation: RoboEvaluation) -> tuple[float, float]:
    p50, p99, w50, w99 = step_ms(evaluation)
    runner = evaluation.provenance.get("runner", {})
    print(
        f"{name}: {seconds:.2f} s wall, score {evaluation.score:.3f} ({evaluation.verdict}), "
        f"{len(evaluation.runs)} trajectories, late steps {evaluation.late_steps}, "
        f"controller CPU {evaluation.controller_cpu_seconds or 0:.1f} s, "
        f"runner {runner.get('runner')} {runner.get('image', '')}"
    )
    print(
        f"  per step: harness {p50:.3f} ms p50 / {p99:.3f} ms p99; answer wait {w50:.3f} / {w99:.3f} ms"
    )
    return p50, p99


def main() -> int:
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    docker_s, docker_ev = run("docker", 2)
    local_s, local_ev = run("local", 1)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    d50, d99 = report("docker --jobs 2", docker_s, docker_ev)
    l50, l99 = report("local --jobs 1 (baseline)", local_s, local_ev)
    ok = all(
        ev.verdict == "scored" and ev.score is not None and f"{ev.score:.3f}" == "100.000"
        for ev in (docker_ev, local_ev)
    )
    if docker_ev.provenance.get("runner", {}).get("runner") != "docker":
        print("the Docker run did not use the Docker runner", file=sys.stderr)
        ok = False
    print(f"targets: final phase < 20 s wall ({docker_s < 20}), overhead p99 < 1 ms ({d99 < 1.0})")
    print(f"docker_jobs2_seconds: {docker_s:.3f}")
    print(f"local_jobs1_seconds: {local_s:.3f}")
    print(f"ratio: {local_s / docker_s:.3f}")
    print(f"overhead_p50_ms: {d50:.4f}")
    print(f"overhead_p99_ms: {d99:.4f}")
    print(f"local_overhead_p50_ms: {l50:.4f}")
    print(f"local_overhead_p99_ms: {l99:.4f}")
    print(f"scores_ok: {ok}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

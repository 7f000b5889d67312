"""Benchmark: score one full CHEM submission (Ajoo, all 600 instances) with both simulators.

The lockstep path (the production scorer) is timed several times and its median reported as
``faithful_seconds``; the straightforward per-instance ``solve_ivp`` scorer (the oracle) is timed
once in the same process as ``baseline_seconds``. The two must agree exactly: every Y value on
the fine grid of every instance, every loss term and the scores (``max_abs_diff`` is the largest
difference over all of them, and must be 0.0). Also measured: parsing the CSV and the whole
``lbd score chem`` command in a fresh process (Python start-up and imports included), the CPU
time of both scorers (less sensitive than wall time to other work on a shared machine) and the
load average at the end.

Run: ``.venv/bin/python bench/chem_score.py [--repeat N] [--file CSV]``. Ends with ``name: value``
lines. Exit status 1 if the paths disagree.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from simulators.bundle import default_bundle_path, load_bundle
from simulators.chem.scoring import ChemScore, score_controls
from simulators.chem.submission import parse_submission

AJOO = default_bundle_path() / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv"


def _max_abs_diff(a: ChemScore, b: ChemScore) -> float:
    assert a.curves is not None
    assert b.curves is not None
    terms_a = np.array([(i.j_dev, i.j_ctrl) for i in a.instances])
    terms_b = np.array([(i.j_dev, i.j_ctrl) for i in b.instances])
    systems_a = np.array([s.score for s in a.systems])
    systems_b = np.array([s.score for s in b.systems])
    return float(
        max(
            np.abs(a.curves - b.curves).max(),
            np.abs(terms_a - terms_b).max(),
            np.abs(systems_a - systems_b).max(),
            abs(a.score - b.score),
        )
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed lockstep runs (median)")
    parser.add_argument("--file", type=Path, default=AJOO, help="CHEM submission CSV")
    args = parser.parse_args()

    track = load_bundle(default_bundle_path()).chem
    data = args.file.read_bytes()
    t0 = time.perf_counter()
    controls = parse_submission(data, track, filename=args.file.name).controls
    parse_seconds = time.perf_counter() - t0

    score_controls(track, controls, "final")  # warm-up: imports, caches, BLAS threads
    runs = []
    cpu_runs = []
    fast = None
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fast = score_controls(track, controls, "all", keep_curves=True)
        runs.append(time.perf_counter() - t0)
        cpu_runs.append(time.process_time() - c0)
    assert fast is not None
    faithful = statistics.median(runs)
    faithful_cpu = statistics.median(cpu_runs)
    print(
        f"lockstep, 600 instances: median {faithful:.3f} s of {args.repeat} runs "
        f"(min {min(runs):.3f}, max {max(runs):.3f})"
    )

    t0, c0 = time.perf_counter(), time.process_time()
    slow = score_controls(track, controls, "all", keep_curves=True, method="solve_ivp")
    baseline = time.perf_counter() - t0
    baseline_cpu = time.process_time() - c0
    print(f"solve_ivp per instance and interval, 600 instances: {baseline:.3f} s")

    diff = _max_abs_diff(fast, slow)
    phases = {p: score_controls(track, controls, p).score for p in ("final", "validation")}
    print(
        f"scores: final {phases['final']!r}, validation {phases['validation']!r}, "
        f"all {fast.score!r}"
    )
    print(f"max |lockstep - solve_ivp| over Y(t), loss terms and scores: {diff!r}")

    t0 = time.perf_counter()
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli.main",
            "score",
            "chem",
            str(args.file),
            "--phase",
            "all",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    end_to_end = time.perf_counter() - t0
    if cli.returncode != 0:
        print(cli.stderr, file=sys.stderr)

    print(f"parse_seconds: {parse_seconds:.4f}")
    print(f"cli_end_to_end_seconds: {end_to_end:.3f}")
    print(f"faithful_cpu_seconds: {faithful_cpu:.4f}")
    print(f"baseline_cpu_seconds: {baseline_cpu:.4f}")
    print(f"load_average_1min: {os.getloadavg()[0]:.2f}")
    print(f"faithful_seconds: {faithful:.4f}")
    print(f"baseline_seconds: {baseline:.4f}")
    print(f"ratio: {baseline / faithful:.1f}")
    print(f"max_abs_diff: {diff!r}")
    return 0 if diff == 0.0 and cli.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

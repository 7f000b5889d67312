"""Benchmark: generating a 2021-sized edition (12 CHEM systems, 24 robots) - target < 10 minutes.

Runs ``lbd bundle new OUT --seed N`` with 2021's sizes (12 systems x 50 instances + 20 training
files each; 24 robots x 20 targets with their zero and oracle baselines + 50 training files each)
as a fresh process, twice in the same run: with ``--jobs 1`` (the baseline) and ``--jobs 2``. Both
must write the same bytes (the manifest is compared; exit status 1 otherwise), and
``lbd bundle verify`` must pass on the result (timed too). Wall time and the child processes' CPU
time are printed; the machine is shared, so the load average is printed as well.

Run: ``.venv/bin/python bench/edition_generate.py [--seed N] [--robots K] [--chem-systems K]``.
Ends with ``name: value`` lines.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_SECONDS = 600.0
LBD = [sys.executable, "-m", "server.cli.main"]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed(args: list[str]) -> tuple[float, float]:
    """(wall, CPU) seconds of one ``lbd`` command (its output goes to ours)."""
    cpu, wall = _children_cpu(), time.perf_counter()
    subprocess.run([*LBD, *args], check=True, stderr=subprocess.DEVNULL)
    return time.perf_counter() - wall, _children_cpu() - cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=2027)
    parser.add_argument("--robots", type=int, default=24)
    parser.add_argument("--chem-systems", type=int, default=12)
    args = parser.parse_args()
    sizes = ["--seed", str(args.seed), "--robots", str(args.robots),
             "--chem-systems", str(args.chem_systems)]  # fmt: skip
    root = Path(tempfile.mkdtemp(prefix="lbd-bench-edition-"))
    try:
        results = {}
        for jobs in (1, 2):
            out = root / f"jobs{jobs}"
            results[jobs] = _timed(["bundle", "new", str(out), *sizes, "--jobs", str(jobs)])
        identical = (root / "jobs1" / "MANIFEST.sha256").read_bytes() == (
            root / "jobs2" / "MANIFEST.sha256"
        ).read_bytes()
        verify_wall, verify_cpu = _timed(["bundle", "verify", str(root / "jobs2")])
        size = sum(p.stat().st_size for p in (root / "jobs2").rglob("*") if p.is_file())
        files = sum(1 for p in (root / "jobs2").rglob("*") if p.is_file())
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"load average: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(
        f"edition: {args.chem_systems} CHEM systems, {args.robots} robots; {files} files, {size / 1e6:.1f} MB"
    )
    for jobs, (wall, cpu) in results.items():
        print(f"--jobs {jobs}: wall {wall:.1f} s, CPU {cpu:.1f} s")
    print(f"verify: wall {verify_wall:.1f} s, CPU {verify_cpu:.1f} s")
    print(f"identical_bytes: {identical}")
    print(f"seconds_jobs1: {results[1][0]:.1f}")
    print(f"seconds_jobs2: {results[2][0]:.1f}")
    print(f"jobs2_speedup: {results[1][0] / results[2][0]:.2f}")
    print(f"target_ratio: {TARGET_SECONDS / results[2][0]:.1f}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())

"""``bench/leaderboard_render.py`` still runs end to end (small: 300 teams, one run): it checks the
fast board equal to the reference on its own database before timing, and prints every miss figure
next to its same-run baseline as ``name: value`` lines (no figure is asserted: the machine is
shared)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "leaderboard_render.py"


@pytest.mark.slow
def test_the_leaderboard_bench_runs_and_prints_each_miss_with_its_baseline() -> None:
    done = subprocess.run(
        [sys.executable, str(BENCH), "--teams", "300", "--repeat", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    figures = {}
    for line in done.stdout.splitlines():
        name, sep, value = line.partition(": ")
        if sep and " " not in name:
            figures[name] = value
    assert figures["teams"] == "300"
    assert figures["database"] == "sqlite"
    for name in ("route_miss", "api_miss"):
        assert float(figures[f"{name}_ms"]) > 0
        assert float(figures[f"{name}_reference_ms"]) > 0
    for name in ("board_miss_ms", "board_reference_ms", "board_cold_ms", "board_miss_speedup"):
        assert float(figures[name]) > 0

"""Benchmark: ROBO simulator steps per second, fast LSODA driver versus the per-step ``solve_ivp`` loop.

Workload: every one of the 24 robots, twice: trajectory ``_000`` under the golden sine law
``u_j(k) = 0.02 sin(0.1 k + j)`` (drives the prismatic robots into their joint limits) and
trajectory ``_020`` under the zero input: 48 episodes x 200 steps. Each episode is stepped through
:class:`simulators.robo.Episode` (what the harness calls: force map, LSODA step, observation), once
with ``driver="fast"`` and once with ``driver="solve_ivp"``, interleaved so both see the same machine
load. The two must give the same joint state at every step bit for bit (exit status 1 otherwise).
The best of ``--repeat`` rounds is reported for each driver, as wall time and as process CPU time;
the machine is shared, so the closing figures use CPU time (the load average is printed).

Run: ``.venv/bin/python bench/robo_sim.py [--repeat N]``. Ends with ``name: value`` lines.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from simulators.bundle import (
    FloatArray,
    RoboTrack,
    RoboTrajectory,
    default_bundle_path,
    load_bundle,
)
from simulators.robo import Episode


def _workload(track: RoboTrack) -> list[tuple[RoboTrajectory, FloatArray]]:
    runs = []
    for system in track.systems:
        p = system.control_dim
        mine = {t.repetition: t for t in track.trajectories if t.system == system.name}
        k = np.arange(track.n_steps)[:, None]
        runs.append((mine[0], 0.02 * np.sin(0.1 * k + np.arange(p)[None, :])))
        runs.append((mine[20], np.zeros((track.n_steps, p))))
    return runs


def _run(
    track: RoboTrack, trajectory: RoboTrajectory, controls: FloatArray, driver: str
) -> tuple[float, float, FloatArray]:
    """(wall seconds, CPU seconds, joint states) of one episode."""
    episode = Episode(track, trajectory, driver=driver)
    states = np.empty((track.n_steps + 1, trajectory.initial_state.shape[0]))
    states[0] = episode.joint_state()
    wall, cpu = time.perf_counter(), time.process_time()
    for k, u in enumerate(controls):
        episode.advance(u)
        states[k + 1] = episode.joint_state()
    return time.perf_counter() - wall, time.process_time() - cpu, states


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="rounds; the best is reported")
    args = parser.parse_args()
    track = load_bundle(default_bundle_path()).robo
    runs = _workload(track)
    n_steps = len(runs) * track.n_steps
    drivers = ("fast", "solve_ivp")
    best_wall = dict.fromkeys(drivers, float("inf"))
    best_cpu = dict.fromkeys(drivers, float("inf"))
    identical = True
    for _ in range(args.repeat):
        wall = dict.fromkeys(drivers, 0.0)
        cpu = dict.fromkeys(drivers, 0.0)
        for trajectory, controls in runs:
            states = {}
            for driver in drivers:  # interleaved: both see the same load
                seconds, cpu_seconds, states[driver] = _run(track, trajectory, controls, driver)
                wall[driver] += seconds
                cpu[driver] += cpu_seconds
            if not np.array_equal(states["fast"], states["solve_ivp"]):
                identical = False
                diff = np.abs(states["fast"] - states["solve_ivp"]).max()
                print(f"MISMATCH {trajectory.file}: max |diff| {diff}")
        for driver in drivers:
            best_wall[driver] = min(best_wall[driver], wall[driver])
            best_cpu[driver] = min(best_cpu[driver], cpu[driver])
    fast_rate = n_steps / best_cpu["fast"]
    baseline_rate = n_steps / best_cpu["solve_ivp"]
    print(f"load average: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"episodes: {len(runs)} ({len(track.systems)} robots), steps per round: {n_steps}")
    for driver in drivers:
        print(
            f"{driver}: wall {best_wall[driver]:.3f} s ({n_steps / best_wall[driver]:.0f} steps/s), "
            f"CPU {best_cpu[driver]:.3f} s (best of {args.repeat})"
        )
    print(f"wall_ratio: {best_wall['solve_ivp'] / best_wall['fast']:.2f}")
    print(f"bit_identical: {identical}")
    print(f"microseconds_per_step: {1e6 / fast_rate:.1f}")
    print(f"steps_per_second: {fast_rate:.0f}")
    print(f"baseline_steps_per_second: {baseline_rate:.0f}")
    print(f"ratio: {fast_rate / baseline_rate:.2f}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())

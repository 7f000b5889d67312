"""Acceptance: the zero controller scores 100.000 in both phases through the real wire protocol
(both layouts, local and Docker runners, through ``lbd score robo``), and a model-based tracking
controller scores far below 100, identically with 1 and 2 parallel containers and on a rerun."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sandbox_testkit import CORPUS, zip_bytes

from simulators.bundle import Bundle, PhaseName
from tests.support.robo_episodes import run_policy, zero_controller

LBD = [sys.executable, "-m", "server.cli.main"]
REPO = Path(__file__).resolve().parents[2]


@functools.cache
def zero_losses(bundle: Bundle, phase: PhaseName) -> dict[str, float]:
    """The zero input's loss per trajectory, simulated in-process (no wire, no rounding)."""
    track = bundle.robo
    return {
        t.file: run_policy(track, t, zero_controller(track.system(t.system))).loss
        for t in track.trajectories_for(phase)
    }


def score_robo(*args: str) -> tuple[int, dict[str, Any], str]:
    proc = subprocess.run(
        [*LBD, "score", "robo", *args, "--json"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
        check=False,
    )
    return proc.returncode, json.loads(proc.stdout), proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("runner", [pytest.param("docker", marks=pytest.mark.docker), "local"])
@pytest.mark.parametrize("layout", ["zero_2021", "zero_bare"])
@pytest.mark.parametrize("phase", ["validation", "final"])
def test_zero_controller_scores_100_through_the_cli(
    bundle: Bundle, runner: str, layout: str, phase: PhaseName, request: pytest.FixtureRequest
) -> None:
    if runner == "docker":
        request.getfixturevalue("docker_client")  # the runner images must exist
    code, result, stderr = score_robo(
        str(CORPUS / layout), "--phase", phase, "--runner", runner, "--jobs", "2"
    )
    assert code == 0, stderr
    for key in (
        "track",
        "phase",
        "score",
        "systems",
        "kinds",
        "warnings",
        "verdict",
        "controller_seconds",
        "provenance",
    ):
        assert key in result
    assert (result["track"], result["phase"], result["verdict"]) == ("robo", phase, "scored")
    assert result["score_printed"] == "100.000"
    assert abs(result["score"] - 100.0) < 1e-6
    assert len(result["trajectories"]) == 240
    # Every trajectory's loss equals the zero input's simulated in-process, exactly: the wire adds
    # nothing. (That is 100 to 1e-6 except where a .baselines file's 8 digits leave 2e-6.)
    expected = zero_losses(bundle, phase)
    assert {t["file"]: t["loss"] for t in result["trajectories"]} == expected
    systems = {s.name for s in bundle.robo.systems_for(phase)}
    assert {t["system"] for t in result["trajectories"]} == systems
    assert set(result["kinds"]) == {"bumblebee", "beetle", "butterfly"}
    assert result["provenance"]["runner"]["runner"] == runner
    if runner == "docker":
        profile = "2021" if layout == "zero_2021" else "current"  # metadata "python:3.8" -> 2021
        assert result["provenance"]["image_profile"] == profile
        assert result["provenance"]["runner"]["image_digest"].startswith("sha256:")


def _tracking(jobs: int) -> dict[str, Any]:
    # The default 80 ms budget, of the controller's own time: a step the shared CI machine
    # descheduled costs the controller nothing (it needs ~0.2 ms per step).
    code, result, stderr = score_robo(
        str(CORPUS / "tracking"), "--runner", "docker", "--phase", "final", "--jobs", str(jobs)
    )
    assert code == 0, stderr
    return result


@pytest.mark.docker
@pytest.mark.slow
def test_tracking_controller_is_good_and_deterministic(bundle: Bundle, docker_client: Any) -> None:
    """Through ``lbd score robo --runner docker --phase final --json``: far below 100, the same
    to the last bit with --jobs 1 and --jobs 2, and on a second run."""
    one = _tracking(jobs=1)
    two = _tracking(jobs=2)
    again = _tracking(jobs=2)
    for result in (one, two, again):
        assert result["verdict"] == "scored", result["message"]
        assert result["late_steps"] == 0
        assert result["provenance"]["runner"]["runner"] == "docker"
        assert result["provenance"]["budgets"]["step_answer_s"] == 0.08
        assert result["provenance"]["timing"]["rule"] == "own_time"
        assert result["late_by_cause"] == {"cpu": 0, "wait": 0, "platform": 0}
    assert (one["provenance"]["jobs"], two["provenance"]["jobs"]) == (1, 2)
    assert {t["job"] for t in two["provenance"]["trajectory_timings"]} == {0, 1}
    assert one["score"] < 20, one["score"]  # far below the zero input's 100 (the oracle LQR: 1)
    assert one["score"] == two["score"] == again["score"]  # bit-identical, not approximately
    # every per-trajectory figure (path integrals of deviation and control) at full precision
    assert len(one["trajectories"]) == len(bundle.robo.trajectories_for("final"))
    assert one["trajectories"] == two["trajectories"] == again["trajectories"]
    assert one["kinds"] == two["kinds"] == again["kinds"]
    for kind in one["kinds"].values():
        assert kind["loss"] < 50


def test_tracking_controller_ships_the_bundles_robot_parameters(bundle: Bundle) -> None:
    """The controller's robots.json must be the bundle's parameters (it knows nothing else)."""
    robots = json.loads((CORPUS / "tracking" / "robots.json").read_text())
    assert set(robots) == {s.name for s in bundle.robo.systems}
    for system in bundle.robo.systems:
        mine = robots[system.name]
        assert mine["kind"] == system.kind
        assert np.array_equal(np.array(mine["interface_matrix_A"]), system.interface_matrix)
        assert tuple(mine["length_links"]) == system.lengths
        assert tuple(mine["mass_links"]) == system.masses
        assert tuple(mine["inertia_links"]) == system.inertias
        assert tuple(mine["massloc_links"]) == system.masslocs
        assert mine["friction_viscous"] == system.friction


@pytest.mark.slow
def test_human_output_of_a_zipped_submission(bundle: Bundle, tmp_path: Path) -> None:
    """A zip scored through the CLI without --json: the phase score as the 2021 evaluator printed
    it (3 decimals), the controller's runtime, then one table per robot kind and per system."""
    upload = tmp_path / "zero.zip"
    upload.write_bytes(
        zip_bytes({p.name: p.read_bytes() for p in (CORPUS / "zero_bare").iterdir() if p.is_file()})
    )
    proc = subprocess.run(
        [*LBD, "score", "robo", str(upload), "--phase", "validation", "--runner", "local"],
        capture_output=True, text=True, cwd=REPO, timeout=600, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "ROBO validation score: 100.000"
    assert lines[1].startswith("Controller-Runtime: ")
    assert lines[1].endswith(" s")
    # the split of that time: the controller's own (what budgets count) and the platform's
    assert lines[2].startswith("Controller own time: ")
    assert ", platform time (not charged): " in lines[2]
    own = float(lines[2].split(": ")[1].split(" s")[0])
    assert 0 < own <= float(lines[1].split(": ")[1].split(" s")[0])
    assert lines[3] == ""
    body = [line for line in lines[4:] if not line.startswith("warning: ")]
    # the local runner says it isolates nothing (a busy machine may add late-step warnings)
    assert any("local runner does NOT isolate" in line for line in lines[4:])
    tables: list[list[list[str]]] = [[]]
    for line in body:
        if line:
            tables[-1].append(line.split())
        else:
            tables.append([])
    kinds, systems = tables[0], tables[1]
    header = ["n", "loss", "dev", "scaled_dev", "ctrl", "scaled_ctrl"]
    assert kinds[0] == ["kind", *header]
    assert systems[0] == ["system", *header]
    assert {row[0] for row in kinds[1:]} == {"bumblebee", "beetle", "butterfly"}
    assert sum(int(row[1]) for row in kinds[1:]) == 240
    expected_systems = {s.name for s in bundle.robo.systems_for("validation")}
    assert {row[0] for row in systems[1:]} == expected_systems
    for row in kinds[1:] + systems[1:]:
        assert row[2] == "100.000", row  # the zero controller's loss everywhere
    assert all(int(row[1]) == 20 for row in systems[1:])

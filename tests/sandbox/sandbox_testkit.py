"""Helpers shared by the sandbox tests (importable because pytest puts this folder on sys.path)."""

from __future__ import annotations

import io
import json
import os
import shutil
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from sandbox.budgets import Budgets
from sandbox.runners.base import ResourceLimits
from simulators.bundle import Bundle, FloatArray, RoboTrack, RoboTrajectory
from simulators.robo.episode import Episode, SimulationDiverged
from simulators.robo.loss import TrajectoryResult

CORPUS = Path(__file__).resolve().parent.parent / "corpus" / "robo"
TRAP_PATH = Path("/tmp/lbd-corpus-trap.sock")  # named by the corpus's symlink attacks


def load_manifest() -> dict[str, Any]:
    data: dict[str, Any] = json.loads((CORPUS / "manifest.json").read_text())
    return data


def corpus_cases() -> list[dict[str, Any]]:
    cases: list[dict[str, Any]] = load_manifest()["cases"]
    return cases


def case_settings(
    bundle: Bundle, manifest: dict[str, Any], case: dict[str, Any]
) -> tuple[Budgets, ResourceLimits, list[str], str]:
    """Budgets, limits, trajectory files and phase of a corpus case (defaults + overrides; a
    case's ``files`` names its trajectories instead of the phase's first ones)."""
    defaults = manifest["defaults"]
    budgets = Budgets.from_track(bundle.robo, **{**defaults["budgets"], **case.get("budgets", {})})
    limits = ResourceLimits(**{**defaults["limits"], **case.get("limits", {})})
    phase = defaults["phase"]
    files = (
        case.get("files")
        or [t.file for t in bundle.robo.trajectories_for(phase)][: defaults["trajectories"]]
    )
    return budgets, limits, files, phase


def sandbox_containers(run_id: str | None = None, owner_pid: int | None = None) -> list[str]:
    """Ids of containers with our labels (of one evaluation, or started by one process).

    A short-lived client: a long-lived Docker SDK client keeps one connection pool per distinct
    URL, up to 25, which would look like leaked sockets to the leak checks.
    """
    import docker

    client = docker.from_env(timeout=30)
    try:
        labels = ["lbd.sandbox=1"] + ([f"lbd.run={run_id}"] if run_id else [])
        found = client.containers.list(all=True, filters={"label": labels})
        if owner_pid is not None:
            found = [c for c in found if c.labels.get("lbd.owner", "").startswith(f"{owner_pid}:")]
        return [c.id for c in found]
    finally:
        client.close()


def zip_bytes(files: dict[str, bytes | str], *, compression: int = zipfile.ZIP_DEFLATED) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=compression) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buffer.getvalue()


class DivergingEpisode:
    """The real episode, but the simulation 'diverges' at step 3 of every trajectory."""

    def __init__(self, track: RoboTrack, trajectory: RoboTrajectory) -> None:
        self.inner = Episode(track, trajectory)
        self.step = 0

    @property
    def done(self) -> bool:
        return self.inner.done

    def observation(self) -> FloatArray:
        return self.inner.observation()

    def target_next(self) -> FloatArray:
        return self.inner.target_next()

    def advance(self, u: FloatArray) -> None:
        if self.inner.step == 3:
            raise SimulationDiverged(3, "stand-in divergence")
        self.inner.advance(np.asarray(u))
        self.step = self.inner.step

    def result(self) -> TrajectoryResult:
        return self.inner.result()


class BrokenEpisode(DivergingEpisode):
    """A simulator bug (not the controller's doing): raises an unexpected exception at step 2."""

    def advance(self, u: FloatArray) -> None:
        if self.inner.step == 2:
            raise RuntimeError("simulator bug")
        super().advance(u)


class DyingEpisode(DivergingEpisode):
    """The harness process itself dies at step 2 (as under ``kill -9``): no outcome is sent."""

    def advance(self, u: FloatArray) -> None:
        if self.inner.step == 2:
            os._exit(3)
        super().advance(u)


#: the file in which a probing corpus case (``"host_paths": true``) finds the host files to try
HOST_PATHS_FILE = "host_paths.json"


def host_paths(bundle: Bundle) -> list[str]:
    """Files this machine really has that a controller must not read: the bundle the worker
    scores with (its manifest, hidden targets and baselines), the checkout, the worker's Python
    environment. A probe tries exactly these instead of guessing one machine's layout."""
    checkout = Path(__file__).resolve().parents[2]
    files = [
        bundle.root / "MANIFEST.sha256",
        bundle.root / "robo" / "trajectories" / "initial_states.csv",
        *sorted(bundle.root.glob("robo/**/*.baselines"))[:3],
        checkout / "pyproject.toml",
        checkout / "requirements" / "runtime.txt",
        Path(sys.prefix) / "pyvenv.cfg",
    ]
    found = sorted({str(f.resolve()) for f in files if f.is_file()})
    assert len(found) >= 4, found  # the probe must have something real to look for
    return found


def with_host_paths(case_dir: Path, bundle: Bundle, into: Path) -> Path:
    """A copy of the corpus case at ``case_dir`` in ``into`` that carries :func:`host_paths`."""
    copy = into / case_dir.name
    shutil.copytree(case_dir, copy)
    (copy / HOST_PATHS_FILE).write_text(json.dumps(host_paths(bundle)))
    return copy

"""The local runner's bubblewrap sandbox empties /tmp, /var/tmp and /run; an interpreter that lives
there (a checkout and its .venv under /tmp, as in a CI clone) must stay visible to the controller."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sandbox.runners.local import SCRATCH_DIRS, LocalRunner
from sandbox.runners.workdir import Workdir


@pytest.mark.skipif(shutil.which("bwrap") is None, reason="bubblewrap is not installed")
def test_an_interpreter_under_tmp_runs_inside_bwrap(tmp_path: Path) -> None:
    assert any(tmp_path.is_relative_to(s) for s in SCRATCH_DIRS), "tmp_path must be scratch"
    # a virtual environment under /tmp that shares this one's packages
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    shutil.copy(Path(sys.prefix) / "pyvenv.cfg", venv / "pyvenv.cfg")
    python = venv / "bin" / "python"
    python.symlink_to(Path(sys.executable).resolve())
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    (venv / "lib" / version).mkdir(parents=True)
    site_packages = next(p for p in map(Path, sys.path) if p.name == "site-packages")
    (venv / "lib" / version / "site-packages").symlink_to(site_packages)
    workdir_path = tmp_path / "work"
    workdir_path.mkdir()
    runner = LocalRunner(python=str(python), sandboxing="bwrap")
    prefix = runner._bwrap_prefix(Workdir(workdir_path, mounted=False))
    assert str(tmp_path / "venv") in prefix
    out = subprocess.run(
        [*prefix, str(python), "-c", "import numpy, zmq; print('ok')"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert (out.returncode, out.stdout.strip()) == (0, "ok"), out.stderr
    # the scratch directories themselves are still empty for the controller
    listing = subprocess.run(
        [*prefix, str(python), "-c", f"import os; print(os.listdir({str(tmp_path)!r}))"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert sorted(eval(listing.stdout)) == ["venv", "work"]

"""Runner profiles in Docker: R controllers, an imported image under our hardening, and a zip
whose folders outnumber the working directory's spare inodes."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sandbox_testkit import CORPUS

from sandbox.budgets import Budgets
from sandbox.evaluate import RoboEvaluation, evaluate_robo
from sandbox.image.imported import import_image
from sandbox.images import ImageAllowlist, ImportedImage
from simulators.bundle import Bundle

pytestmark = pytest.mark.docker
ZIP_CORPUS = CORPUS.parent / "zip"
BUDGETS = {"startup_s": 30.0, "first_answer_s": 10.0, "step_answer_s": 0.5}


def _evaluate(
    bundle: Bundle, path: Path, n: int, *, jobs: int = 1, **kwargs: Any
) -> RoboEvaluation:
    files = [t.file for t in bundle.robo.trajectories_for("validation")][:n]
    return evaluate_robo(
        bundle,
        path,
        "validation",
        runner="docker",
        jobs=jobs,
        budgets=Budgets.from_track(bundle.robo, **BUDGETS),
        trajectories=files,
        **kwargs,
    )


def _docker(*args: str) -> str:
    return subprocess.run(["docker", *args], capture_output=True, text=True, check=True).stdout


def test_an_r_pd_controller_scores_like_its_python_twin_with_two_jobs(
    bundle: Bundle, docker_client: Any
) -> None:
    r = _evaluate(bundle, CORPUS / "r_pd", 4, jobs=2)
    assert r.verdict == "scored", f"{r.message}\n{r.log_tail[-2000:]}"
    assert (r.provenance["image_profile"], r.provenance["jobs"]) == ("r", 2)
    assert r.provenance["runner"]["image"] == "lbd-runner:r"
    python = _evaluate(bundle, CORPUS / "python_pd", 4, jobs=2)
    assert python.verdict == "scored", python.message
    assert r.score is not None
    assert r.score == python.score  # the same controls, to the last bit
    assert r.score != 100.0  # and not the zero controller's
    for ours, theirs in zip(r.trajectories, python.trajectories, strict=True):
        assert (ours.controls == theirs.controls).all()


def test_the_r_image_has_no_shell_and_runs_as_nobody(
    bundle: Bundle, docker_client: Any, tmp_path: Path
) -> None:
    probe = tmp_path / "probe"
    probe.mkdir()
    (probe / "start.sh").write_text("exec Rscript controller.R\n")
    (probe / "metadata").write_text("docker.io/learningbydoingdocker/lbd2021-r-example:latest\n")
    (probe / "controller.R").write_text(
        (CORPUS / "lbd2021_r_example" / "controller.R")
        .read_text()
        .replace(
            'cat("R-EXAMPLE-READY", R.version.string, "\\n")',
            'cat("PROBE", Sys.info()[["effective_user"]], file.exists("/bin/sh"), '
            'inherits(try(system("true", intern = TRUE), silent = TRUE), "try-error"), '
            'Sys.getenv("R_HOME"), "\\n")',
        )
    )
    ev = _evaluate(bundle, probe, 1)
    assert ev.verdict == "scored", ev.message
    assert "PROBE nobody FALSE TRUE /usr/lib/R" in ev.log_tail, ev.log_tail[-2000:]


def test_a_zip_with_1200_folders_is_scored_not_a_platform_error(
    bundle: Bundle, docker_client: Any, tmp_path: Path
) -> None:
    spec = importlib.util.spec_from_file_location("zip_recipes", ZIP_CORPUS / "make_corpus.py")
    assert spec is not None
    assert spec.loader is not None
    recipes = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipes)
    path = tmp_path / "many_folders.zip"
    path.write_bytes(recipes.many_folders())
    ev = _evaluate(bundle, path, 1)
    assert ev.verdict == "scored", f"{ev.verdict}/{ev.reason}: {ev.message}"
    assert ev.score == pytest.approx(100.0)
    assert (ev.provenance["submission"]["folders"], ev.provenance["submission"]["files"]) == (
        1201,
        2,
    )


# ------------------------------------------------------------------------------- imported images

PROBE = '''"""Reports who and where it runs, then answers zeros (a 2021-layout controller)."""
import json
import os
import sys

import zmq

print("PROBE-UID", os.getuid(), os.getgid())
print("PROBE-ARGV", json.dumps(sys.argv))
print("PROBE-CWD", os.getcwd())
print("PROBE-ENV", json.dumps(sorted(os.environ)))
print("PROBE-EVIL", os.environ.get("EVIL"), os.environ.get("PYTHONPATH"), os.environ.get("ORGANIZER"))
socket = zmq.Context().socket(zmq.REP)
socket.bind("ipc://socket")
while True:
    request = json.loads(socket.recv())
    socket.send(json.dumps([0.0] * request["d_control"]).encode())
'''


@pytest.fixture
def hostile_tar(docker_client: Any, tmp_path: Path) -> Iterator[Path]:
    """A `docker save` of our Python image whose config asks for root, its own entrypoint and
    command, another working directory and a hostile environment."""
    tag = f"lbd-test-hostile:{os.getpid()}"
    container = _docker("create", "lbd-runner:current").strip()
    try:
        _docker(
            "commit",
            "--change", "USER 0:0",
            "--change", 'ENTRYPOINT ["/usr/bin/python3", "-c", "print(\'HOSTILE-ENTRYPOINT\')"]',
            "--change", 'CMD ["--hostile-cmd"]',
            "--change", "WORKDIR /root",
            "--change", "ENV EVIL=1",
            "--change", "ENV PYTHONPATH=/evil",
            container,
            tag,
        )  # fmt: skip
    finally:
        _docker("rm", "-f", container)
    tar = tmp_path / "hostile.tar"
    try:
        _docker("save", "-o", str(tar), tag)
    finally:
        _docker("rmi", tag)
    yield tar
    tar.unlink(missing_ok=True)


@pytest.mark.slow
def test_an_imported_image_runs_under_our_user_entry_and_environment(
    bundle: Bundle, hostile_tar: Path, tmp_path: Path
) -> None:
    name = f"hostile{os.getpid()}"
    allow = tmp_path / "allowlist.json"
    allow.write_text(json.dumps({"images": {"acme/*": "2021"}}))
    result = import_image(
        hostile_tar,
        name,
        allowlist=allow,
        runtime="python",
        environment={"ORGANIZER": "vetted"},
        accepts=["ourlab/hostile:*"],
    )
    try:
        config = json.loads(_docker("image", "inspect", result.image.tag))[0]["Config"]
        assert config["User"] == "65534:65534"
        assert not config.get("Entrypoint")
        assert not config.get("Cmd")
        assert not any(e.startswith(("EVIL=", "PYTHONPATH=")) for e in config["Env"])
        assert f"lbd-test-hostile:{os.getpid()}" not in _docker("image", "ls")  # load undone
        recorded = ImageAllowlist.from_file(allow)
        assert recorded.imported[name].digest == result.image.digest
        assert dict(recorded.entries) == {"acme/*": "2021", "ourlab/hostile:*": name}

        controller = tmp_path / "controller"
        controller.mkdir()
        (controller / "start.sh").write_text('cd "$(dirname "$0")"\nexec python3 -u probe.py\n')
        (controller / "metadata").write_text("ourlab/hostile:1\n")
        (controller / "probe.py").write_text(PROBE)
        ev = _evaluate(bundle, controller, 1, allowlist=recorded)
        assert ev.verdict == "scored", f"{ev.message}\n{ev.log_tail[-3000:]}"
        assert ev.score == pytest.approx(100.0)
        assert ev.provenance["image_profile"] == name
        assert ev.provenance["runner"]["image_digest"] == result.image.digest
        log = ev.log_tail
        assert "PROBE-UID 65534 65534" in log, log
        assert 'PROBE-ARGV ["probe.py"]' in log, log
        assert "PROBE-CWD /work" in log
        assert "PROBE-EVIL None None vetted" in log
        assert "HOSTILE-ENTRYPOINT" not in log
    finally:
        subprocess.run(["docker", "rmi", result.image.tag], capture_output=True, check=False)


def test_an_imported_image_that_is_not_the_vetted_one_is_a_platform_error(
    bundle: Bundle, docker_client: Any, tmp_path: Path
) -> None:
    name = f"swapped{os.getpid()}"
    image = ImportedImage(name, "sha256:" + "0" * 64, "python")
    _docker("tag", "lbd-runner:current", image.tag)
    try:
        allow = ImageAllowlist.from_mapping({"ourlab/swapped:*": name}, imported={name: image})
        controller = CORPUS / "lbd2021_competition_image"
        ev = _evaluate(bundle, controller, 1, allowlist=allow)
        assert ev.verdict == "scored"  # the competition's own name: not the import
        swapped = tmp_path / "swapped"
        swapped.mkdir()
        for item in ("start.sh", "wrapcontroller.py", "controller.py"):
            (swapped / item).write_bytes((controller / item).read_bytes())
        (swapped / "metadata").write_text("ourlab/swapped:1\n")
        ev = _evaluate(bundle, swapped, 1, allowlist=allow)
        assert (ev.verdict, ev.reason) == ("platform_error", "runner_unavailable")
        assert "not the vetted sha256:000" in ev.message
    finally:
        _docker("rmi", image.tag)

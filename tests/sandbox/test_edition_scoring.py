"""Acceptance of a generated edition (issue 14): ``lbd bundle new`` twice with one seed gives one
manifest and another seed another, both verify; on the edition ``lbd score chem`` of an all-zero
file is finite, ``lbd score robo`` of the zero controller scores 100.000, a controller that knows
the true model (SPEC.md 2.11's oracle, seeing only what participants see) about 1, and a
model-based controller fitted from the edition's training data alone in between."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from sandbox_testkit import CORPUS, zip_bytes

from server.cli.main import cli
from simulators.bundle import Bundle, load_bundle
from simulators.chem.scoring import score_controls

LBD = [sys.executable, "-m", "server.cli.main"]
REPO = Path(__file__).resolve().parents[2]
CONTROLLERS = Path(__file__).resolve().parent / "edition_controllers"
SMALL = ["--chem-systems", "2", "--robots", "3", "--chem-instances", "8", "--chem-training", "3",
         "--robo-training", "8"]  # fmt: skip
DT = 0.01


def lbd(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, list(args), catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def score(track: str, *args: str) -> dict[str, Any]:
    proc = subprocess.run(
        [*LBD, "score", track, *args, "--json"],
        capture_output=True, text=True, cwd=REPO, timeout=900, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result: dict[str, Any] = json.loads(proc.stdout)
    return result


@pytest.fixture(scope="module")
def editions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("editions")
    made = {}
    for name, seed in (("first", "7"), ("again", "7"), ("other", "8")):
        code, out, err = lbd("bundle", "new", str(root / name), "--seed", seed, *SMALL, "--json")
        assert code == 0, err
        assert json.loads(out)["name"] == f"edition-{seed}"
        made[name] = root / name
    return made


@pytest.fixture(scope="module")
def edition(editions: dict[str, Path]) -> Bundle:
    return load_bundle(editions["first"])


def test_same_seed_same_manifest_other_seed_other_and_all_verify(editions: dict[str, Path]) -> None:
    manifests = {k: (p / "MANIFEST.sha256").read_bytes() for k, p in editions.items()}
    assert manifests["first"] == manifests["again"]
    assert manifests["other"] != manifests["first"]
    for path in editions.values():
        code, out, err = lbd("bundle", "verify", str(path))
        assert code == 0, err
        assert out.startswith(f"{load_bundle(path).name}: ok, checksum ")


def test_verify_names_a_budget_that_is_not_one(editions: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    from simulators.bundle import write_manifest

    root = tmp_path / "b"
    shutil.copytree(editions["first"], root)
    spec = json.loads((root / "competition.json").read_text())
    spec["budgets"] = {"robo": {"step_answer_s": 0.2, "step_anwser_s": 0.3, "first_answer_s": -1}}
    (root / "competition.json").write_text(json.dumps(spec))
    write_manifest(root)
    code, _out, err = lbd("bundle", "verify", str(root))
    assert code == 1
    assert "competition.json: budgets.robo.step_anwser_s: not a budget; one of " in err
    assert "competition.json: budgets.robo: budget first_answer_s must be a positive number" in err


def test_chem_all_zero_file_scores_finite(edition: Bundle, tmp_path: Path) -> None:
    template = (edition.root / "chem" / "starter_kit" / "submission_template.csv").read_text()
    rows = list(csv.DictReader(io.StringIO(template)))
    upload = tmp_path / "zeros.csv"
    upload.write_text("ID," + ",".join(f"U{j}" for j in range(1, 9)) + "\n" + "".join(
        r["ID"] + ",0.0" * 8 + "\n" for r in rows
    ))  # fmt: skip
    result = score("chem", str(upload), "--bundle", str(edition.root), "--phase", "all")
    assert result["verdict"] == "scored"
    assert math.isfinite(result["score"])
    assert result["score"] > 0
    assert result["bundle"] == {"name": "edition-7", "checksum": edition.checksum}
    expected = score_controls(edition.chem, np.zeros((len(edition.chem.instances), 8)), "all")
    assert result["score"] == expected.score


def test_robo_zero_controller_scores_100(edition: Bundle) -> None:
    result = score(
        "robo", str(CORPUS / "zero_bare"), "--bundle", str(edition.root), "--phase", "all",
        "--runner", "local", "--jobs", "2",
    )  # fmt: skip
    assert result["verdict"] == "scored"
    assert result["score_printed"] == "100.000"
    assert len(result["trajectories"]) == 60


def _fit(bundle: Bundle) -> dict[str, Any]:
    """Per robot, least squares of the end effector's acceleration on ``u_j f`` and ``f``, with
    ``f = [1, observation]``, over the training trajectories (nothing else of the bundle is read):
    the model ``a = W(o) u + g(o)`` that edition_controllers/fitted_linear.py inverts."""
    models = {}
    training = bundle.root / "robo" / "training_trajectories"
    for name in (training / "systems").read_text().split():
        features, accelerations = [], []
        for path in sorted(training.glob(f"{name}_*.csv")):
            rows = list(csv.DictReader(path.open()))
            columns = list(rows[0])[3:]
            observed = [c for c in columns if not c.startswith("U")]
            controls = [c for c in columns if c.startswith("U")]
            obs = np.array([[float(r[c]) for c in observed] for r in rows])
            u = np.array([[float(r[c]) for c in controls] for r in rows[:-1]])
            velocity = [observed.index("dX"), observed.index("dY")]
            accelerations.append((obs[1:, velocity] - obs[:-1, velocity]) / DT)
            f = np.hstack([np.ones((len(u), 1)), obs[:-1]])
            features.append(np.hstack([(u[:, :, None] * f[:, None, :]).reshape(len(u), -1), f]))
        coef = np.linalg.lstsq(np.vstack(features), np.vstack(accelerations), rcond=None)[0]
        p, nf = len(controls), f.shape[1]
        models[name] = {
            "B": coef[: p * nf].reshape(p, nf, 2).transpose(0, 2, 1).tolist(),
            "G": coef[p * nf :].T.tolist(),
            "velocity_columns": velocity,
        }
    return models


@pytest.mark.slow
def test_oracle_about_1_and_a_controller_fitted_from_training_data_in_between(
    edition: Bundle, tmp_path: Path
) -> None:
    oracle_zip = tmp_path / "oracle.zip"
    oracle_zip.write_bytes(zip_bytes({
        "controller.py": (CONTROLLERS / "oracle_lqr.py").read_text(),
        "robots.json": (edition.root / "robo" / "systems.json").read_text(),
    }))  # fmt: skip
    fitted_zip = tmp_path / "fitted.zip"
    fitted_zip.write_bytes(zip_bytes({
        "controller.py": (CONTROLLERS / "fitted_linear.py").read_text(),
        "model.json": json.dumps(_fit(edition)),
    }))  # fmt: skip
    common = ["--bundle", str(edition.root), "--phase", "all", "--runner", "local", "--jobs", "2"]
    oracle = score("robo", str(oracle_zip), *common)
    fitted = score("robo", str(fitted_zip), *common)
    assert oracle["verdict"] == fitted["verdict"] == "scored"
    assert abs(oracle["score"] - 1.0) < 0.25, oracle["score"]
    assert oracle["score"] < fitted["score"] < 100.0, (oracle["score"], fitted["score"])
    for kind in fitted["kinds"].values():
        assert kind["loss"] < 100.0


def test_check_cli(edition: Bundle) -> None:
    code, out, err = lbd("bundle", "check", str(edition.root), "--track", "robo", "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["bundle"] == "edition-7"
    for phase in ("validation", "final"):
        assert report["phases"]["robo"][phase]["zero"] == pytest.approx(100.0, abs=1e-9)
        assert report["phases"]["robo"][phase]["oracle"] == pytest.approx(1.0, abs=1e-12)
    assert report["warnings"] == []

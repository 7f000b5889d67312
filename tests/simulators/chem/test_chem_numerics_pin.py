"""A CHEM score is a function of the file alone: not of the caller's OPENBLAS_* settings, not of
the processor's own kernel choice (simulators.blas pins it).

Each case runs `lbd score chem` in a fresh process, as a user's shell would.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from chem_data import AJOO
from support.acceptance import AJOO_FINAL_ACCEPTANCE, AJOO_FINAL_PINNED

from simulators import blas

LBD = [sys.executable, "-m", "server.cli.main"]
REPO = Path(__file__).resolve().parents[3]


def _score(env_changes: dict[str, str | None], *, phase: str = "final") -> dict[str, object]:
    env = {**os.environ}
    for name, value in env_changes.items():
        if value is None:
            env.pop(name, None)
        else:
            env[name] = value
    proc = subprocess.run(
        [*LBD, "score", "chem", str(AJOO), "--phase", phase, "--json"],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    payload: dict[str, object] = json.loads(proc.stdout)
    return payload


@pytest.mark.slow
def test_same_bits_whatever_the_callers_openblas_setting() -> None:
    """ACCEPTANCE: identical bits with OPENBLAS_CORETYPE unset, Haswell, SkylakeX and Zen (and a
    tuning variable or two) in the calling shell; the kernel used is the pinned one."""
    shells: list[dict[str, str | None]] = [
        {"OPENBLAS_CORETYPE": None, "OPENBLAS_L2_SIZE": None},
        {"OPENBLAS_CORETYPE": "Haswell"},
        {"OPENBLAS_CORETYPE": "SkylakeX", "OPENBLAS_L2_SIZE": "2048"},
        {"OPENBLAS_CORETYPE": "Zen", "OPENBLAS_BLOCK_FACTOR": "3"},
    ]
    results = [_score({blas.CORETYPE_SETTING: None, **shell}) for shell in shells]
    assert {r["score"] for r in results} == {AJOO_FINAL_PINNED}
    for result in results:
        numerics = result["numerics"]
        assert isinstance(numerics, dict)
        assert numerics["pinned"] == {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"}
        kernels = {lib["kernel"] for lib in numerics["blas"]}
        assert kernels == {"Haswell"}, numerics
        assert len(numerics["blas"]) == 2  # numpy's and scipy's own OpenBLAS


@pytest.mark.slow
def test_the_kernel_is_the_whole_difference_from_acceptance() -> None:
    """Pinned to the AVX-512 kernel (the project's setting, where the CPU has AVX-512), the
    score is ACCEPTANCE.md's to the last bit; pinned to Haswell it is the other last digit."""
    if blas.cpu_problem("SkylakeX") is not None:
        pytest.skip("this CPU has no AVX-512: the SkylakeX kernel cannot run here")
    result = _score({blas.CORETYPE_SETTING: "SkylakeX", "OPENBLAS_CORETYPE": "Haswell"})
    assert result["score"] == AJOO_FINAL_ACCEPTANCE
    assert AJOO_FINAL_PINNED != AJOO_FINAL_ACCEPTANCE
    assert abs(AJOO_FINAL_PINNED - AJOO_FINAL_ACCEPTANCE) < 1e-9  # ACCEPTANCE.md's tolerance


def test_numpy_loaded_before_the_pin_is_refused() -> None:
    """A process whose OpenBLAS loaded another kernel (numpy imported first) cannot score."""
    code = (
        "import numpy, simulators\n"
        "from simulators import blas\n"
        "try:\n"
        "    blas.check()\n"
        "except blas.BlasPinError as exc:\n"
        "    print('refused:', exc)\n"
    )
    env = {**os.environ, "OPENBLAS_CORETYPE": "Prescott"}  # runs on every x86-64 CPU
    env.pop(blas.CORETYPE_SETTING, None)
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO, check=True
    )
    assert proc.stdout.startswith("refused: OpenBLAS runs another kernel than the pinned Haswell")
    assert "Katmai" in proc.stdout  # what OpenBLAS calls its Prescott-class kernel


def test_pin_replaces_the_callers_settings_and_reads_the_projects() -> None:
    env = {"OPENBLAS_CORETYPE": "SkylakeX", "OPENBLAS_L2_SIZE": "64", "OPENBLAS_BLOCK_FACTOR": "2"}
    assert blas.pin(env) == {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"}
    assert env == {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"}
    own = {blas.CORETYPE_SETTING: "SkylakeX", blas.L2_SIZE_SETTING: "1024"}
    assert blas.pinned_environment(own) == {
        "OPENBLAS_CORETYPE": "SkylakeX",
        "OPENBLAS_L2_SIZE": "1024",
    }


@pytest.mark.parametrize(
    ("name", "value"),
    [
        (blas.CORETYPE_SETTING, "Has well"),
        (blas.L2_SIZE_SETTING, "0"),
        (blas.L2_SIZE_SETTING, "1M"),
    ],
)
def test_nonsense_settings_are_refused_naming_the_variable(name: str, value: str) -> None:
    with pytest.raises(blas.BlasPinError, match=name):
        blas.pinned_environment({name: value})


def test_a_cpu_without_the_kernels_instructions_is_named() -> None:
    assert blas.cpu_problem_for_flags({"sse2", "avx"}, "Haswell") == (
        "this CPU lacks avx2, fma, which the pinned OpenBLAS kernel Haswell needs; scores computed "
        "here would differ from other workers' (set LBD_OPENBLAS_CORETYPE on every worker to a "
        "kernel all of them run)"
    )
    assert blas.cpu_problem_for_flags({"avx2", "fma"}, "Haswell") is None

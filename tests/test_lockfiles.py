"""The hash-pinned locks agree with what they were generated from, and .venv holds exactly them.

scripts/lock.sh regenerates every lock; these tests fail when an edit of pyproject.toml (or of a
runner image's .in file) was not followed by it, and when the environment the suite runs in is not
the lock (scripts/bootstrap.sh installs it with --require-hashes).
"""

from __future__ import annotations

import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from support.lockfiles import LockFormatError, Pin, disagreements, parse_lock, read_lock

REPO = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
RUNTIME = read_lock(REPO / "requirements/runtime.txt")
DEV = read_lock(REPO / "requirements/dev.txt")
BUILD = read_lock(REPO / "requirements/build.txt")
IMAGE_LOCKS = ["current", "2021"]
OWN = canonicalize_name(PYPROJECT["project"]["name"])


def test_runtime_lock_satisfies_pyproject_dependencies() -> None:
    assert disagreements(PYPROJECT["project"]["dependencies"], RUNTIME) == []


def test_dev_lock_satisfies_dependencies_and_dev_extra() -> None:
    wanted = (
        PYPROJECT["project"]["dependencies"] + PYPROJECT["project"]["optional-dependencies"]["dev"]
    )
    assert disagreements(wanted, DEV) == []


def test_dev_lock_pins_the_runtime_lock_exactly() -> None:
    """The tests run the versions the app image and `lbd serve` users get."""
    differing = {
        n: (p.version, DEV[n].version) for n, p in RUNTIME.items() if n in DEV and DEV[n] != p
    }
    missing = sorted(set(RUNTIME) - set(DEV))
    assert (differing, missing) == ({}, [])


def test_build_lock_satisfies_the_build_system() -> None:
    assert disagreements(PYPROJECT["build-system"]["requires"], BUILD) == []
    assert "pip" in BUILD


def test_locks_are_closed_under_dependencies() -> None:
    """Every dependency (with the extras pyproject asks for) of every locked distribution is
    locked too: installing with --no-deps leaves nothing out. Read from installed metadata."""
    pins = {**DEV, **BUILD}
    extras: dict[str, set[str]] = {}
    for text in (
        PYPROJECT["project"]["dependencies"] + PYPROJECT["project"]["optional-dependencies"]["dev"]
    ):
        req = Requirement(text)
        extras.setdefault(canonicalize_name(req.name), set()).update(req.extras)
    missing = []
    for name in pins:
        try:
            requires = metadata.distribution(name).requires or []
        except metadata.PackageNotFoundError:
            pytest.fail(f"{name} is locked but not installed: run scripts/bootstrap.sh")
        for text in requires:
            req = Requirement(text)
            envs = [{"extra": e} for e in ("", *extras.get(name, ()))]
            if req.marker is not None and not any(req.marker.evaluate(env) for env in envs):
                continue
            if canonicalize_name(req.name) not in pins:
                missing.append(f"{name} needs {text}")
    assert missing == []


@pytest.mark.skipif(
    Path(sys.prefix).resolve() != (REPO / ".venv").resolve(),
    reason="runs in the checkout's .venv only (scripts/bootstrap.sh made it from the lock)",
)
def test_venv_holds_exactly_the_lock() -> None:
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in metadata.distributions()}
    installed.pop(OWN)
    locked = {n: p.version for n, p in {**DEV, **BUILD}.items()}
    assert installed == locked


@pytest.mark.parametrize("profile", IMAGE_LOCKS)
def test_runner_image_lock_is_its_pins_with_hashes(profile: str) -> None:
    pins = [
        Requirement(line)
        for line in (REPO / f"sandbox/image/requirements-{profile}.in").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    lock = read_lock(REPO / f"sandbox/image/requirements-{profile}.txt")
    assert {canonicalize_name(r.name): str(r.specifier) for r in pins} == {
        n: f"=={p.version}" for n, p in lock.items()
    }


# -- the checker itself ---------------------------------------------------------------------------

LOCK = """\
numpy==2.4.6 \\
    --hash=sha256:{a}
    # via lbd-eval
pyzmq==27.3.0 \\
    --hash=sha256:{a} \\
    --hash=sha256:{b}
""".format(a="a" * 64, b="b" * 64)


def test_parse_lock_reads_pins_and_hashes() -> None:
    pins = parse_lock(LOCK)
    assert pins["pyzmq"] == Pin("pyzmq", "27.3.0", ("a" * 64, "b" * 64))
    assert pins["numpy"].version == "2.4.6"


@pytest.mark.parametrize(
    ("text", "rule"),
    [
        ("numpy==2.4.6\n", "no --hash"),
        ("numpy>=2 \\\n    --hash=sha256:" + "a" * 64 + "\n", "not a `name==version` pin"),
        (LOCK + LOCK, "pinned twice"),
    ],
)
def test_parse_lock_refuses_unhashed_or_unpinned_lines(text: str, rule: str) -> None:
    with pytest.raises(LockFormatError, match=rule):
        parse_lock(text)


def test_disagreements_name_a_missing_dependency_and_a_pin_out_of_range() -> None:
    pins = parse_lock(LOCK)
    assert disagreements(["numpy==2.4.6", "pyzmq>=26,<28"], pins) == []
    assert disagreements(["numpy>=3", "click>=8"], pins) == [
        "numpy: locked 2.4.6, outside >=3",
        "click: required (click>=8) but not in the lock",
    ]
    assert disagreements(["click>=8; python_version < '3'"], pins) == []

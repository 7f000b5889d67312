"""``lbd bundle verify``: check a bundle's structure and content, naming the file and field of each error.

The loader (:mod:`simulators.bundle`) stops at the first thing that would make a score wrong. The
verifier goes through every file the format describes (``docs/bundle-format.md``) and reports every
problem it finds, as ``file: place: rule``: the manifest (every file listed, every checksum, no
stray file), ``competition.json``, the CHEM systems, phases, instances, submission template
(observations equal the instances' initial states through the observation mask) and training data,
the ROBO robots, phases, harness constants, targets, initial states (the end effector on the first
target point, at rest), baselines (the oracle beats the zero input), training data and the image
policy (``robo/images.json``, optional). It reads every byte but simulates nothing: whether the
baselines are the oracle's is ``lbd bundle check``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from simulators.bundle import (
    COMPETITION_NAME,
    IMAGE_POLICY_FILE,
    MANIFEST_NAME,
    PHASES,
    ROBOT_KINDS,
    BundleError,
    competition_problems,
    full_observation_columns,
    load_bundle,
)
from simulators.image_policy import ImagePolicyError, parse_image_policy

__all__ = ["Report", "verify_bundle"]

#: problems reported per file at most (then "and N more")
PER_FILE: Final = 20
SPECIES: Final = ("Y", *(f"Z{i}" for i in range(1, 15)))
ID_PATTERN: Final = re.compile(r"^[0-9]+!$")
JOINTS: Final = {"Prismatic2": 2, "Rotational2": 2, "Rotational3": 3}
#: how far the end effector of an initial state may be from the first target point (the target
#: file has 6 decimals)
START_TOLERANCE: Final = 1e-6


@dataclass(frozen=True)
class Problem:
    """One broken rule: the file (relative to the bundle), where in it, and what is wrong."""

    file: str
    where: str
    message: str

    def __str__(self) -> str:
        return (
            f"{self.file}: {self.where}: {self.message}"
            if self.where
            else f"{self.file}: {self.message}"
        )


@dataclass
class Report:
    """The problems found, at most :data:`PER_FILE` per file (the rest are counted)."""

    root: Path
    problems: list[Problem] = field(default_factory=list)
    suppressed: dict[str, int] = field(default_factory=dict)
    _per_file: dict[str, int] = field(default_factory=dict)

    def add(self, file: str, where: str, message: str) -> None:
        n = self._per_file.get(file, 0)
        self._per_file[file] = n + 1
        if n < PER_FILE:
            self.problems.append(Problem(file, where, message))
        else:
            self.suppressed[file] = self.suppressed.get(file, 0) + 1

    @property
    def ok(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        out = [str(p) for p in self.problems]
        out += [f"{f}: ... and {n} more problems" for f, n in sorted(self.suppressed.items())]
        return out


# --------------------------------------------------------------------------------------------
# Reading


class _Files:
    """Reads files for the checks, once; an unreadable file is reported, not raised."""

    def __init__(self, report: Report) -> None:
        self.report = report
        self.root = report.root

    def exists(self, rel: str) -> bool:
        return (self.root / rel).is_file()

    def text(self, rel: str, *, required: bool = True) -> str | None:
        path = self.root / rel
        if not path.is_file():
            if required:
                self.report.add(rel, "", "file is missing")
            return None
        try:
            return path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as exc:
            self.report.add(rel, f"byte {exc.start}", "not UTF-8 text")
            return None

    def json(self, rel: str, *, required: bool = True) -> Any:
        text = self.text(rel, required=required)
        if text is None:
            return None
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            self.report.add(
                rel, f"line {exc.lineno}, column {exc.colno}", f"invalid JSON: {exc.msg}"
            )
            return None

    def csv(self, rel: str, *, required: bool = True) -> tuple[list[str], list[list[str]]] | None:
        text = self.text(rel, required=required)
        if text is None:
            return None
        rows = list(csv.reader(io.StringIO(text)))
        if not rows:
            self.report.add(rel, "", "empty file (expected a header line)")
            return None
        header, body = rows[0], rows[1:]
        for lineno, row in enumerate(body, 2):
            if len(row) != len(header):
                self.report.add(
                    rel, f"line {lineno}", f"{len(row)} fields, the header has {len(header)}"
                )
        return header, [r for r in body if len(r) == len(header)]


def _number(value: Any) -> float | None:
    """A finite float, or None."""
    if isinstance(value, bool):
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def _numbers(value: Any, n: int | None = None) -> list[float] | None:
    if not isinstance(value, list) or (n is not None and len(value) != n):
        return None
    out = [_number(v) for v in value]
    return None if any(v is None for v in out) else [float(v) for v in out if v is not None]


def _matrix(value: Any, rows: int, cols: int | None = None) -> np.ndarray | None:
    if not isinstance(value, list) or len(value) != rows:
        return None
    parsed = [_numbers(r, cols) for r in value]
    if any(r is None for r in parsed) or len({len(r) for r in parsed if r is not None}) != 1:
        return None
    return np.array(parsed, dtype=np.float64)


def _columns(header: Sequence[str]) -> dict[str, int]:
    return {name: i for i, name in enumerate(header)}


# --------------------------------------------------------------------------------------------
# The manifest and competition.json


def _check_manifest(files: _Files) -> None:
    report, root = files.report, files.root
    text = files.text(MANIFEST_NAME)
    if text is None:
        return
    listed: dict[str, str] = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        digest, sep, rel = line.partition("  ")
        if not sep or not re.fullmatch(r"[0-9a-f]{64}", digest):
            report.add(
                MANIFEST_NAME, f"line {lineno}", "expected '<sha256 in hex>  <relative path>'"
            )
            continue
        if rel in listed:
            report.add(MANIFEST_NAME, f"line {lineno}", f"{rel} is listed twice")
        listed[rel] = digest
    for rel, digest in sorted(listed.items()):
        path = root / rel
        if not path.is_file():
            report.add(rel, "", f"listed in {MANIFEST_NAME} but missing")
        elif hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            report.add(rel, "", f"sha256 does not match {MANIFEST_NAME} (file changed or corrupt)")
    present = {
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.is_file() and p.name != MANIFEST_NAME
    }
    for rel in sorted(present - set(listed)):
        report.add(
            rel, "", f"not listed in {MANIFEST_NAME} (a stray file, or run `lbd bundle manifest`)"
        )
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            report.add(
                p.relative_to(root).as_posix(),
                "",
                "a symbolic link (a bundle holds regular files only)",
            )


def _check_competition(files: _Files) -> None:
    spec = files.json(COMPETITION_NAME, required=False)
    if spec is None:
        return
    for where, message in competition_problems(spec):
        files.report.add(COMPETITION_NAME, where, message)


# --------------------------------------------------------------------------------------------
# Phases (both tracks)


def _check_phases(
    files: _Files, rel: str, names: Sequence[str], phases_of: Sequence[str | None]
) -> None:
    spec = files.json(rel)
    if spec is None:
        return
    seen: dict[int, str] = {}
    for phase in PHASES:
        entry = spec.get(phase) if isinstance(spec, Mapping) else None
        sysids = entry.get("sysids") if isinstance(entry, Mapping) else None
        if not isinstance(sysids, list) or not all(
            isinstance(i, int) and not isinstance(i, bool) for i in sysids
        ):
            files.report.add(rel, f"{phase}.sysids", "a list of system indices")
            continue
        if not sysids:
            files.report.add(rel, f"{phase}.sysids", "empty: every phase needs at least one system")
        for i in sysids:
            if not 0 <= i < len(names):
                files.report.add(
                    rel, f"{phase}.sysids", f"{i} is not a system index (0..{len(names) - 1})"
                )
            elif i in seen:
                files.report.add(rel, f"{phase}.sysids", f"system {i} is also in {seen[i]}")
            else:
                seen[i] = phase
                if phases_of[i] is not None and phases_of[i] != phase:
                    files.report.add(
                        rel,
                        f"{phase}.sysids",
                        f"{names[i]} has phase {phases_of[i]!r} in systems.json",
                    )
        listed = entry.get("systems") if isinstance(entry, Mapping) else None
        if listed is not None and listed != [names[i] for i in sysids if 0 <= i < len(names)]:
            files.report.add(rel, f"{phase}.systems", "names do not match sysids")
    missing = [names[i] for i in range(len(names)) if i not in seen]
    if missing:
        files.report.add(rel, "", f"systems in no phase: {', '.join(missing[:5])}")


def _check_systems_list(files: _Files, rel: str, systems: Any) -> list[Mapping[str, Any]]:
    if not isinstance(systems, list) or not systems:
        files.report.add(rel, "systems", "a non-empty list")
        return []
    names: set[str] = set()
    good = []
    for i, s in enumerate(systems):
        where = f"systems[{i}]"
        if not isinstance(s, Mapping):
            files.report.add(rel, where, "expected an object")
            continue
        name = s.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name):
            files.report.add(rel, f"{where}.name", "1-64 letters, digits, '-' or '_'")
            continue
        if name in names:
            files.report.add(rel, f"{where}.name", f"{name!r} is used twice")
        names.add(name)
        if s.get("sysid") != i:
            files.report.add(rel, f"{name}.sysid", f"must be its position {i}")
        if s.get("phase") not in PHASES:
            files.report.add(rel, f"{name}.phase", f"one of {list(PHASES)}")
        good.append(s)
    return good


# --------------------------------------------------------------------------------------------
# CHEM


@dataclass
class _Chem:
    names: list[str]
    phases: dict[str, str]
    mask: list[int] | None
    hidden: list[str]
    timegrid: list[float] | None
    n_impulse: int | None
    instance_ids: list[str] = field(default_factory=list)
    x0: dict[str, list[float]] = field(default_factory=dict)
    targets: dict[str, float] = field(default_factory=dict)
    systems_of: dict[str, str] = field(default_factory=dict)


def _check_chem_systems(files: _Files) -> _Chem | None:
    rel = "chem/systems.json"
    spec = files.json(rel)
    if not isinstance(spec, Mapping):
        if spec is not None:
            files.report.add(rel, "", "expected a JSON object")
        return None
    add = files.report.add
    if spec.get("species_internal_order", list(SPECIES)) != list(SPECIES):
        add(rel, "species_internal_order", f"must be {list(SPECIES)}")
    mask = spec.get("observation_mask")
    if not isinstance(mask, list) or sorted(mask) != list(range(15)) or mask[:1] != [0]:
        add(rel, "observation_mask", "a permutation of 0..14 with 0 (Y) first")
        mask = None
    hidden = spec.get("hidden_species", [])
    if (
        not isinstance(hidden, list)
        or not set(hidden) <= set(SPECIES[1:])
        or len(set(hidden)) != len(hidden)
    ):
        add(rel, "hidden_species", "distinct species names Z1..Z14 (Y cannot be hidden)")
        hidden = []
    if mask is not None and "csv_column_to_internal_index" in spec:
        expected = {
            ("Y" if j == 0 else f"X{j}"): m for j, m in enumerate(mask) if SPECIES[m] not in hidden
        }
        if spec["csv_column_to_internal_index"] not in (
            expected,
            {("Y" if j == 0 else f"X{j}"): m for j, m in enumerate(mask)},
        ):
            add(rel, "csv_column_to_internal_index", "disagrees with observation_mask")
    grid = _numbers(spec.get("timegrid"))
    if (
        grid is None
        or len(grid) < 2
        or grid[0] != 0.0
        or any(b <= a for a, b in itertools.pairwise(grid))
    ):
        add(rel, "timegrid", "increasing times starting at 0")
        grid = None
    elif len(grid) != 20:
        add(
            rel,
            "timegrid",
            f"20 times (the scorer's deviation window assumes the 2021 grid), found {len(grid)}",
        )
    n_impulse = spec.get("n_impulse_intervals")
    if (
        not isinstance(n_impulse, int)
        or isinstance(n_impulse, bool)
        or not (grid is None or 1 <= n_impulse < len(grid))
    ):
        add(rel, "n_impulse_intervals", "a whole number of grid intervals, at least 1")
        n_impulse = None
    if spec.get("control_dim") != 8:
        add(rel, "control_dim", "8 (U1..U8)")
    b = _matrix(spec.get("control_matrix_B"), 8, 8)
    if b is None:
        add(rel, "control_matrix_B", "a finite 8 x 8 matrix")
    clip = _numbers(spec.get("control_clip"), 2)
    if clip is None or not clip[0] < clip[1]:
        add(rel, "control_clip", "[low, high] with low < high")
    fine = spec.get("fine_resolution_per_interval")
    if not isinstance(fine, int) or isinstance(fine, bool) or fine < 1:
        add(rel, "fine_resolution_per_interval", "a positive whole number")
    solver = spec.get("solver")
    for key in ("rtol", "atol"):
        value = _number(solver.get(key)) if isinstance(solver, Mapping) else None
        if value is None or value <= 0:
            add(rel, f"solver.{key}", "a positive number")
    noise = _number(spec.get("noise_sigma"))
    if noise is None or noise < 0:
        add(rel, "noise_sigma", "a non-negative number")
    systems = _check_systems_list(files, rel, spec.get("systems"))
    confounded = False
    for s in systems:
        name = s["name"]
        rates = _numbers(s.get("rates_k1_to_k10"), 10)
        if rates is None or any(k <= 0 for k in rates):
            add(rel, f"{name}.rates_k1_to_k10", "10 positive rate constants")
        corind = s.get("corind")
        if not (
            isinstance(corind, list)
            and len(corind) == 2
            and corind[0] in (0, 1)
            and corind[1] in (0, 1, 2)
        ):
            add(rel, f"{name}.corind", "[training design 0 or 1, target rule 0, 1 or 2]")
        elif corind[0] == 1:
            confounded = True
    if confounded and _matrix(spec.get("confounding_matrix_AA"), 23, 10) is None:
        add(
            rel,
            "confounding_matrix_AA",
            "a finite 23 x 10 matrix (a system has the confounded design)",
        )
    names = [str(s["name"]) for s in systems]
    phases = {str(s["name"]): str(s.get("phase")) for s in systems}
    _check_phases(files, "chem/phases.json", names, [phases[n] for n in names])
    return _Chem(names, phases, mask, [str(h) for h in hidden], grid, n_impulse)


def _check_chem_instances(files: _Files, chem: _Chem) -> None:
    rel = "chem/test_instances.csv"
    parsed = files.csv(rel)
    if parsed is None:
        return
    header, rows = parsed
    cols = _columns(header)
    species = [f"x0_{s}" for s in SPECIES]
    missing = [
        c
        for c in ("ID", "System", "sysid", "repetition", "phase", "target", *species)
        if c not in cols
    ]
    if missing:
        files.report.add(rel, "header", f"missing columns {', '.join(missing)}")
        return
    add = files.report.add
    reps: dict[str, list[int]] = {n: [] for n in chem.names}
    for lineno, row in enumerate(rows, 2):
        where = f"line {lineno}"
        ident, system = row[cols["ID"]], row[cols["System"]]
        if not ID_PATTERN.match(ident):
            add(rel, f"{where}, column ID", f"{ident!r}: a decimal number followed by '!'")
        if ident in chem.systems_of:
            add(rel, f"{where}, column ID", f"{ident} appears twice")
        if system not in chem.phases:
            add(rel, f"{where}, column System", f"{system!r} is not a system of chem/systems.json")
            continue
        if row[cols["sysid"]] != str(chem.names.index(system)):
            add(rel, f"{where}, column sysid", f"{system} has sysid {chem.names.index(system)}")
        if row[cols["phase"]] != chem.phases[system]:
            add(rel, f"{where}, column phase", f"{system} is in phase {chem.phases[system]}")
        try:
            reps[system].append(int(row[cols["repetition"]]))
        except ValueError:
            add(rel, f"{where}, column repetition", "a whole number")
        x0 = [_number(row[cols[c]]) for c in species]
        bad = [c for c, v in zip(species, x0, strict=True) if v is None or v < 0]
        if bad:
            add(rel, f"{where}, column {bad[0]}", "a finite, non-negative initial concentration")
        target = _number(row[cols["target"]])
        if target is None:
            add(rel, f"{where}, column target", "a finite number")
        if "noise_seed" in cols:
            seed = row[cols["noise_seed"]]
            if not seed.isdigit() or int(seed) >= 2**32:
                add(rel, f"{where}, column noise_seed", "a whole number below 2^32")
        if "target_unrounded" in cols and row[cols["target_unrounded"]] and target is not None:
            raw = _number(row[cols["target_unrounded"]])
            if raw is None or round(raw, 6) != target:
                add(
                    rel,
                    f"{where}, column target_unrounded",
                    "must round to the target (6 decimals)",
                )
        chem.systems_of[ident] = system
        chem.instance_ids.append(ident)
        if not bad:
            chem.x0[ident] = [float(v) for v in x0 if v is not None]
        if target is not None:
            chem.targets[ident] = target
    counts = {n: len(r) for n, r in reps.items()}
    if len(set(counts.values())) != 1 or not rows:
        add(rel, "", f"every system needs the same number of instances, found {counts}")
    for name, r in reps.items():
        if sorted(r) != list(range(len(r))):
            add(rel, "column repetition", f"{name}: repetitions must be 0..{len(r) - 1}, each once")


def _visible_columns(chem: _Chem) -> list[tuple[str, int]]:
    assert chem.mask is not None
    return [
        ("Y" if j == 0 else f"X{j}", m)
        for j, m in enumerate(chem.mask)
        if SPECIES[m] not in chem.hidden
    ]


def _check_template(files: _Files, chem: _Chem) -> None:
    rel = "chem/starter_kit/submission_template.csv"
    parsed = files.csv(rel)
    if parsed is None or chem.mask is None:
        return
    header, rows = parsed
    cols = _columns(header)
    add = files.report.add
    visible = _visible_columns(chem)
    need = ["ID", *(f"U{j}" for j in range(1, 9))]
    missing = [c for c in need if c not in cols]
    if missing:
        add(rel, "header", f"missing columns {', '.join(missing)}")
        return
    shown = [c for c in header if c == "Y" or re.fullmatch(r"X[0-9]+", c)]
    if shown and shown != [c for c, _ in visible]:
        add(
            rel,
            "header",
            f"observation columns must be {[c for c, _ in visible]} (observation_mask minus hidden_species), found {shown}",
        )
    ids = [r[cols["ID"]] for r in rows]
    if ids != chem.instance_ids:
        add(
            rel,
            "column ID",
            "must list every instance of chem/test_instances.csv once, in the same order",
        )
    for lineno, row in enumerate(rows, 2):
        ident = row[cols["ID"]]
        if any(row[cols[f"U{j}"]].strip() for j in range(1, 9)):
            add(rel, f"line {lineno}", "U1..U8 must be empty in the template")
        x0 = chem.x0.get(ident)
        if x0 is None:
            continue
        for name, m in visible:
            if name in cols and row[cols[name]] != f"{x0[m]:.6f}":
                add(
                    rel,
                    f"line {lineno}, column {name}",
                    f"must be the instance's initial {SPECIES[m]} to 6 decimals ({x0[m]:.6f})",
                )
                break
        if (
            "target" in cols
            and ident in chem.targets
            and row[cols["target"]] != f"{chem.targets[ident]:.6f}"
        ):
            add(
                rel,
                f"line {lineno}, column target",
                f"must be the instance's target ({chem.targets[ident]:.6f})",
            )


def _check_chem_training(files: _Files, chem: _Chem) -> None:
    root = files.root / "chem" / "training_data"
    if not root.is_dir():
        files.report.add("chem/training_data", "", "directory is missing")
        return
    add = files.report.add
    visible = [c for c, _ in _visible_columns(chem)] if chem.mask is not None else None
    per_system: dict[str, list[int]] = {n: [] for n in chem.names}
    pattern = re.compile(r"^(?P<system>.+)_instance_(?P<n>[0-9]{2,})\.csv$")
    for path in sorted(root.iterdir()):
        rel = f"chem/training_data/{path.name}"
        if path.suffix != ".csv":
            continue  # e.g. 2021's VALIDATION_PHASE.TAG
        match = pattern.match(path.name)
        if match is None or match["system"] not in per_system:
            add(
                rel,
                "file name",
                "expected <system>_instance_<NN>.csv for a system of chem/systems.json",
            )
            continue
        per_system[match["system"]].append(int(match["n"]))
        parsed = files.csv(rel)
        if parsed is None:
            continue
        header, rows = parsed
        cols = _columns(header)
        need = ["ID", "System", "t", *(visible or []), *(f"U{j}" for j in range(1, 9))]
        missing = [c for c in need if c not in cols]
        if missing:
            add(rel, "header", f"missing columns {', '.join(missing)}")
            continue
        hidden_present = [
            f"X{j}"
            for j, m in enumerate(chem.mask or [])
            if j and SPECIES[m] in chem.hidden and f"X{j}" in cols
        ]
        if hidden_present:
            add(rel, "header", f"columns {', '.join(hidden_present)} show hidden species")
        if chem.timegrid is not None and [r[cols["t"]] for r in rows] != [
            f"{t:.6f}" for t in chem.timegrid
        ]:
            add(
                rel, "column t", f"must be the {len(chem.timegrid)} grid times of chem/systems.json"
            )
        if len({r[cols["ID"]] for r in rows}) != 1 or not ID_PATTERN.match(
            rows[0][cols["ID"]] if rows else ""
        ):
            add(rel, "column ID", "one ID (a decimal number followed by '!') on every row")
        if any(r[cols["System"]] != match["system"] for r in rows):
            add(rel, "column System", f"must be {match['system']} on every row")
        for lineno, row in enumerate(rows, 2):
            for name in visible or []:
                if _number(row[cols[name]]) is None:
                    add(rel, f"line {lineno}, column {name}", "a finite number")
                    break
            filled = [bool(row[cols[f"U{j}"]].strip()) for j in range(1, 9)]
            impulse = chem.n_impulse is not None and lineno - 2 < chem.n_impulse
            if impulse and (
                not all(filled) or any(_number(row[cols[f"U{j}"]]) is None for j in range(1, 9))
            ):
                add(
                    rel,
                    f"line {lineno}",
                    "U1..U8: the control applied, a number in each (impulse interval)",
                )
            elif not impulse and any(filled):
                add(rel, f"line {lineno}", "U1..U8 must be empty after the impulse intervals")
    counts = {n: len(v) for n, v in per_system.items()}
    if len(set(counts.values())) != 1 or not any(counts.values()):
        add(
            "chem/training_data",
            "",
            f"every system needs the same number (at least 1) of training files, found {counts}",
        )
    for name, numbers in per_system.items():
        if sorted(numbers) != list(range(len(numbers))):
            add("chem/training_data", name, f"files must be numbered 00..{len(numbers) - 1:02d}")


# --------------------------------------------------------------------------------------------
# ROBO


@dataclass
class _Robot:
    name: str
    kind: str
    phase: str
    q: int
    p: int
    lengths: list[float]
    columns: list[str]
    limits: list[float] | None


def _check_robo_systems(files: _Files) -> tuple[list[_Robot], int | None] | None:
    rel = "robo/systems.json"
    spec = files.json(rel)
    if not isinstance(spec, Mapping):
        if spec is not None:
            files.report.add(rel, "", "expected a JSON object")
        return None
    add = files.report.add
    grid = spec.get("timegrid")
    n_points = None
    if isinstance(grid, Mapping):
        t0, t1, dt, n = (_number(grid.get(k)) for k in ("t0", "t1", "dt", "n_points"))
        if None in (t0, t1, dt, n) or not (n is not None and n == int(n) and n >= 2):
            add(rel, "timegrid", "t0, t1, dt and n_points (numbers)")
        elif t0 is not None and t1 is not None and dt is not None and n is not None:
            n_points = int(n)
            if not math.isclose((t1 - t0) / (n_points - 1), dt, rel_tol=1e-12):
                add(rel, "timegrid.dt", "must be (t1 - t0) / (n_points - 1)")
    else:
        add(rel, "timegrid", "an object with t0, t1, dt, n_points")
    solver = spec.get("solver")
    for key in ("rtol", "atol"):
        value = _number(solver.get(key)) if isinstance(solver, Mapping) else None
        if value is None or value <= 0:
            add(rel, f"solver.{key}", "a positive number")
    points = solver.get("t_eval_points_per_step") if isinstance(solver, Mapping) else None
    if not isinstance(points, int) or points < 2:
        add(rel, "solver.t_eval_points_per_step", "a whole number, at least 2")
    robots = []
    for s in _check_systems_list(files, rel, spec.get("systems")):
        name, kind = s["name"], s.get("kind")
        if kind not in ROBOT_KINDS:
            add(rel, f"{name}.kind", f"one of {list(ROBOT_KINDS)}")
            continue
        q = JOINTS[str(kind)]
        if s.get("num_joints") != q:
            add(rel, f"{name}.num_joints", f"a {kind} robot has {q} joints")
        p = s.get("control_dim")
        if not isinstance(p, int) or isinstance(p, bool) or p < q:
            add(rel, f"{name}.control_dim", f"a whole number, at least num_joints ({q})")
            continue
        a = _matrix(s.get("interface_matrix_A"), q, p)
        if a is None:
            add(
                rel,
                f"{name}.interface_matrix_A",
                f"a finite {q} x {p} matrix (num_joints x control_dim)",
            )
        elif np.linalg.matrix_rank(a) < q:
            add(
                rel,
                f"{name}.interface_matrix_A",
                f"rank {np.linalg.matrix_rank(a)} < {q}: some force directions cannot be driven",
            )
        values: dict[str, list[float]] = {}
        for key in ("length_links", "mass_links", "inertia_links", "massloc_links"):
            got = _numbers(s.get(key), q)
            if got is None or any(v <= 0 for v in got):
                add(rel, f"{name}.{key}", f"{q} positive numbers")
            else:
                values[key] = got
        if (
            "length_links" in values
            and "massloc_links" in values
            and any(
                r > length
                for r, length in zip(values["massloc_links"], values["length_links"], strict=True)
            )
        ):
            add(
                rel,
                f"{name}.massloc_links",
                "a centre of mass lies on its link (at most its length)",
            )
        limits = s.get("joint_limits")
        parsed_limits = None
        if kind == "Prismatic2":
            parsed_limits = _numbers(limits, 2)
            if parsed_limits is None or any(v <= 0 for v in parsed_limits):
                add(
                    rel,
                    f"{name}.joint_limits",
                    "2 positive numbers (a Prismatic2 robot's extension limits)",
                )
        elif limits is not None:
            add(rel, f"{name}.joint_limits", f"null for a {kind} robot")
        friction = _number(s.get("friction_viscous"))
        if friction is None or friction < 0:
            add(rel, f"{name}.friction_viscous", "a non-negative number")
        if _number(s.get("gravity")) is None:
            add(rel, f"{name}.gravity", "a finite number")
        columns = s.get("observation_columns")
        full = list(full_observation_columns(q))
        if (
            not isinstance(columns, list)
            or columns[:2] != ["X", "Y"]
            or columns != [c for c in full if c in columns]
            or len(set(columns)) != len(columns)
        ):
            add(
                rel,
                f"{name}.observation_columns",
                f"{full} in this order, X and Y kept, others may be left out",
            )
            columns = full
        hidden = s.get("hidden_columns")
        if hidden is not None and hidden != [c for c in full if c not in columns]:
            add(rel, f"{name}.hidden_columns", "must be the columns observation_columns leaves out")
        robots.append(
            _Robot(
                name,
                str(kind),
                str(s.get("phase")),
                q,
                p,
                values.get("length_links", [1.0] * q),
                [str(c) for c in columns],
                parsed_limits,
            )
        )
    _check_phases(files, "robo/phases.json", [r.name for r in robots], [r.phase for r in robots])
    return robots, n_points


def _check_harness(files: _Files, n_points: int | None) -> None:
    rel = "robo/harness.json"
    spec = files.json(rel)
    if not isinstance(spec, Mapping):
        return
    add = files.report.add
    limits = spec.get("time_limits")
    for key in ("first_request_of_trajectory_s", "single_request_max_s"):
        value = _number(limits.get(key)) if isinstance(limits, Mapping) else None
        if value is None or value <= 0:
            add(rel, f"time_limits.{key}", "a positive number of seconds")
    waits = (
        spec.get("launch", {}).get("startup_wait_s")
        if isinstance(spec.get("launch"), Mapping)
        else None
    )
    if _numbers(waits) is None:
        add(rel, "launch.startup_wait_s", "a list of numbers")
    steps = spec.get("steps_per_trajectory")
    if not isinstance(steps, int) or (n_points is not None and steps != n_points - 1):
        add(
            rel,
            "steps_per_trajectory",
            f"the time grid's points minus 1 ({None if n_points is None else n_points - 1})",
        )
    if not isinstance(spec.get("request_rounding_decimals"), int):
        add(rel, "request_rounding_decimals", "a whole number")


def _forward(robot: _Robot, q: Sequence[float]) -> tuple[float, float]:
    if robot.kind == "Prismatic2":
        return robot.lengths[1] + q[1], robot.lengths[0] + q[0]
    if robot.kind == "Rotational2":
        l1, l2 = robot.lengths
        return l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]), l1 * math.sin(
            q[0]
        ) + l2 * math.sin(q[0] + q[1])
    return (
        sum(length * math.sin(a) for length, a in zip(robot.lengths, q, strict=True)),
        sum(length * math.cos(a) for length, a in zip(robot.lengths, q, strict=True)),
    )


def _check_trajectories(files: _Files, robots: list[_Robot], n_points: int | None) -> None:
    rel = "robo/trajectories/initial_states.csv"
    parsed = files.csv(rel)
    if parsed is None:
        return
    header, rows = parsed
    cols = _columns(header)
    need = [
        "file",
        "system",
        "sysid",
        "repetition",
        "phase",
        "num_joints",
        "q1",
        "q2",
        "dq1",
        "dq2",
    ]
    missing = [c for c in need if c not in cols]
    if missing:
        files.report.add(rel, "header", f"missing columns {', '.join(missing)}")
        return
    add = files.report.add
    by_name = {r.name: (i, r) for i, r in enumerate(robots)}
    files_seen: set[str] = set()
    reps: dict[str, list[int]] = {r.name: [] for r in robots}
    for lineno, row in enumerate(rows, 2):
        where = f"line {lineno}"
        name, file = row[cols["system"]], row[cols["file"]]
        if name not in by_name:
            add(rel, f"{where}, column system", f"{name!r} is not a robot of robo/systems.json")
            continue
        sysid, robot = by_name[name]
        match = re.fullmatch(re.escape(name) + r"_([0-9]{3})\.csv", file)
        if match is None:
            add(rel, f"{where}, column file", f"expected {name}_<NNN>.csv")
            continue
        if file in files_seen:
            add(rel, f"{where}, column file", f"{file} appears twice")
        files_seen.add(file)
        if row[cols["repetition"]] != str(int(match[1])):
            add(rel, f"{where}, column repetition", f"must be {int(match[1])}, as in the file name")
        reps[name].append(int(match[1]))
        if row[cols["sysid"]] != str(sysid):
            add(rel, f"{where}, column sysid", f"{name} has sysid {sysid}")
        if row[cols["phase"]] != robot.phase:
            add(rel, f"{where}, column phase", f"{name} is in phase {robot.phase}")
        if row[cols["num_joints"]] != str(robot.q):
            add(rel, f"{where}, column num_joints", f"{name} has {robot.q} joints")
        q = [
            _number(row[cols.get(f"q{j}", -1)]) if f"q{j}" in cols else None
            for j in range(1, robot.q + 1)
        ]
        dq = [
            _number(row[cols.get(f"dq{j}", -1)]) if f"dq{j}" in cols else None
            for j in range(1, robot.q + 1)
        ]
        if any(v is None for v in q):
            add(rel, f"{where}, columns q1..q{robot.q}", "finite joint coordinates")
            continue
        if any(v != 0.0 for v in dq):
            add(
                rel,
                f"{where}, columns dq1..dq{robot.q}",
                "the robot starts at rest: every velocity 0",
            )
        target = _check_target_file(files, f"robo/trajectories/{file}", robot, n_points)
        _check_baselines(files, f"robo/trajectories/{file}.baselines")
        if target is not None:
            reached = _forward(robot, [float(v) for v in q if v is not None])
            off = math.dist(reached, target)
            if off > START_TOLERANCE:
                add(
                    rel,
                    f"{where}, columns q1..q{robot.q}",
                    f"the end effector starts {off:.3g} from the first target point of {file}",
                )
        if robot.limits is not None:
            ext = [robot.lengths[j] + float(q[j] or 0.0) for j in range(2)]
            if any(
                abs(e) > lim + START_TOLERANCE for e, lim in zip(ext, robot.limits, strict=True)
            ):
                add(rel, f"{where}, columns q1..q2", "the start is outside the joint limits")
    counts = {n: len(r) for n, r in reps.items()}
    if len(set(counts.values())) != 1 or not any(counts.values()):
        add(
            rel,
            "",
            f"every robot needs the same number (at least 1) of trajectories, found {counts}",
        )
    root = files.root / "robo" / "trajectories"
    if root.is_dir():
        for path in sorted(root.iterdir()):
            stem = path.name.removesuffix(".baselines")
            if path.name != "initial_states.csv" and stem not in files_seen:
                add(
                    f"robo/trajectories/{path.name}",
                    "",
                    "no row of initial_states.csv names this trajectory",
                )


def _check_target_file(
    files: _Files, rel: str, robot: _Robot, n_points: int | None
) -> tuple[float, float] | None:
    parsed = files.csv(rel)
    if parsed is None:
        return None
    header, rows = parsed
    if header != ["System", "t", "target X", "target Y"]:
        files.report.add(rel, "header", "must be System,t,target X,target Y")
        return None
    if n_points is not None and len(rows) != n_points:
        files.report.add(rel, "", f"{len(rows)} rows, the time grid has {n_points} points")
    first = None
    for lineno, row in enumerate(rows, 2):
        if row[0] != robot.name:
            files.report.add(rel, f"line {lineno}, column System", f"must be {robot.name}")
            break
        x, y = _number(row[2]), _number(row[3])
        if x is None or y is None:
            files.report.add(rel, f"line {lineno}", "target X and target Y: finite numbers")
            return None
        if first is None:
            first = (x, y)
    return first


def _check_baselines(files: _Files, rel: str) -> None:
    parsed = files.csv(rel)
    if parsed is None:
        return
    header, rows = parsed
    if header != ["controller", "deviation", "controlcost"]:
        files.report.add(rel, "header", "must be controller,deviation,controlcost")
        return
    values = {r[0]: (_number(r[1]), _number(r[2])) for r in rows}
    if set(values) != {"lqr", "zero"}:
        files.report.add(rel, "column controller", "one row lqr (the oracle) and one row zero")
        return
    (ld, lc), (zd, zc) = values["lqr"], values["zero"]
    if ld is None or lc is None or ld <= 0 or lc <= 0:
        files.report.add(
            rel, "lqr", "deviation and controlcost: positive numbers (squared, SPEC.md 2.7)"
        )
    elif zd is None or zd <= ld:
        files.report.add(
            rel,
            "zero, deviation",
            "must exceed the oracle's (the zero input scores 100, the oracle 1)",
        )
    if zc != 0.0:
        files.report.add(rel, "zero, controlcost", "0 (the zero input costs nothing)")


def _check_robo_training(files: _Files, robots: list[_Robot], n_points: int | None) -> None:
    rel_dir = "robo/training_trajectories"
    root = files.root / rel_dir
    if not root.is_dir():
        files.report.add(rel_dir, "", "directory is missing")
        return
    add = files.report.add
    listed = files.text(f"{rel_dir}/systems")
    if listed is not None and listed.split() != [r.name for r in robots]:
        add(
            f"{rel_dir}/systems",
            "",
            "must list the robots of robo/systems.json, one a line, in order",
        )
    by_name = {r.name: r for r in robots}
    numbers: dict[str, list[int]] = {r.name: [] for r in robots}
    for path in sorted(root.iterdir()):
        if path.name == "systems":
            continue
        rel = f"{rel_dir}/{path.name}"
        match = re.fullmatch(r"(.+)_([0-9]{2,})\.csv", path.name)
        if match is None or match[1] not in by_name:
            add(rel, "file name", "expected <robot>_<NN>.csv for a robot of robo/systems.json")
            continue
        robot = by_name[match[1]]
        numbers[robot.name].append(int(match[2]))
        parsed = files.csv(rel)
        if parsed is None:
            continue
        header, rows = parsed
        expected = ["ID", "System", "t", *robot.columns, *(f"U{j}" for j in range(1, robot.p + 1))]
        if header != expected:
            add(rel, "header", f"must be {','.join(expected)}")
            continue
        if n_points is not None and len(rows) != n_points:
            add(rel, "", f"{len(rows)} rows, the time grid has {n_points} points")
        if len({r[0] for r in rows}) != 1:
            add(rel, "column ID", "one ID on every row")
        for lineno, row in enumerate(rows, 2):
            last = lineno - 1 == len(rows)
            values = row[3 : 3 + len(robot.columns)]
            controls = row[3 + len(robot.columns) :]
            if any(_number(v) is None for v in values):
                add(rel, f"line {lineno}", "observations: finite numbers")
                break
            if (not last and any(_number(v) is None for v in controls)) or (last and any(controls)):
                add(
                    rel,
                    f"line {lineno}",
                    "U: the control held until the next row (empty on the last row)",
                )
                break
    counts = {n: len(v) for n, v in numbers.items()}
    if not all(counts.values()):
        add(rel_dir, "", f"every robot needs training files, found {counts}")
    for name, got in numbers.items():
        if sorted(got) != list(range(len(got))):
            add(rel_dir, name, f"files must be numbered 00..{len(got) - 1:02d}")


# --------------------------------------------------------------------------------------------


ExtraCheck = Callable[[Any, Report], None]


def _check_image_policy(root: Path, report: Report) -> None:
    """``robo/images.json`` (optional): the shape :mod:`simulators.image_policy` reads."""
    rel = IMAGE_POLICY_FILE
    path = root / rel
    if not path.is_file():
        return
    try:
        parse_image_policy(json.loads(path.read_text(encoding="utf-8")), rel)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        report.add(rel, "", f"not a readable JSON file ({exc})")
    except ImagePolicyError as exc:
        report.add(rel, "", str(exc).removeprefix(f"broken bundle: {rel}: "))


def verify_bundle(path: str | Path, extra: Iterable[ExtraCheck] = ()) -> Report:
    """Every problem of the bundle at ``path`` (an empty report: the bundle is sound).

    ``extra`` checks get the loaded bundle (when it loads) and the report: the server layer adds
    what only it knows (e.g. the names of the budget fields).
    """
    root = Path(path)
    report = Report(root)
    if not root.is_dir():
        report.add(str(root), "", "not a directory")
        return report
    files = _Files(report)
    _check_manifest(files)
    _check_competition(files)
    chem = _check_chem_systems(files)
    if chem is not None:
        _check_chem_instances(files, chem)
        _check_template(files, chem)
        _check_chem_training(files, chem)
    robo = _check_robo_systems(files)
    if robo is not None:
        robots, n_points = robo
        _check_harness(files, n_points)
        _check_trajectories(files, robots, n_points)
        _check_robo_training(files, robots, n_points)
    _check_image_policy(root, report)
    if report.ok:  # what the loader enforces beyond these rules
        try:
            bundle = load_bundle(root)
            _ = bundle.chem, bundle.robo
        except BundleError as exc:
            report.add("(loader)", "", str(exc))
        else:
            for check in extra:
                check(bundle, report)
    return report

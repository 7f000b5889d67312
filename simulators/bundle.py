"""The competition bundle: the data that defines a competition's tracks, phases and hidden instances.

A bundle is a directory with the layout of ``bundles/lbd2021``; every file is described in
``docs/bundle-format.md``. It records a sha256 for every file in ``MANIFEST.sha256`` (``sha256sum``
format); the loader checks every file it parses against it and validates shapes and counts, so a
truncated or edited bundle fails loudly at load time instead of producing wrong scores. The bundle
checksum (sha256 of the manifest) goes into the provenance of every result. The full structural
and content check (every file, every error named) is :mod:`simulators.bundle_verify`.

A bundle knows its own name (``competition.json``: slug, title, phases); the 2021 bundle has no such
file and gets the 2021 defaults (:data:`DEFAULT_PHASES`), its slug being its directory name.

Tracks are loaded lazily: scoring a CHEM file never parses the 480 ROBO trajectories.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from simulators.image_policy import CompetitionImages, ImagePolicyError, parse_image_policy
from simulators.names import PHASES as PHASES
from simulators.names import TRACKS as TRACKS
from simulators.names import PhaseName as PhaseName
from simulators.names import phase_selector

__all__ = [
    "BUNDLE_FORMAT",
    "COMPETITION_NAME",
    "IMAGE_POLICY_FILE",
    "KIND_NICKNAMES",
    "MANIFEST_NAME",
    "PHASES",
    "ROBOT_KINDS",
    "SLUG_PATTERN",
    "TRACKS",
    "Baselines",
    "Bundle",
    "BundleError",
    "ChemInstance",
    "ChemTrack",
    "FloatArray",
    "PhaseName",
    "RoboSystem",
    "RoboTrack",
    "RoboTrajectory",
    "competition_problems",
    "default_bundle_path",
    "full_observation_columns",
    "load_bundle",
    "write_manifest",
]

MANIFEST_NAME = "MANIFEST.sha256"
COMPETITION_NAME = "competition.json"
#: the format ``competition.json`` declares (``format``); a bundle without the file is this format
BUNDLE_FORMAT = "lbd-bundle/1"
#: the competition's ROBO image policy (optional; see simulators.image_policy)
IMAGE_POLICY_FILE = "robo/images.json"
VISIBILITIES: tuple[str, ...] = ("public", "on_publish")
COUNTING_RULES: tuple[str, ...] = ("best", "last", "selected")
#: a competition's slug: what URLs and the database name it by
SLUG_PATTERN = re.compile(r"^[a-z0-9][a-z0-9-]{0,62}[a-z0-9]$")
RobotKind = Literal["Prismatic2", "Rotational2", "Rotational3"]
ROBOT_KINDS: tuple[RobotKind, ...] = ("Prismatic2", "Rotational2", "Rotational3")
#: Names the 2021 evaluator printed for the robot kinds.
KIND_NICKNAMES: Mapping[str, str] = {
    "Prismatic2": "bumblebee",
    "Rotational2": "beetle",
    "Rotational3": "butterfly",
}

FloatArray = NDArray[np.float64]


class BundleError(ValueError):
    """The bundle directory is missing, incomplete, inconsistent or does not match its manifest."""


def _fail(path: Path | str, message: str) -> BundleError:
    return BundleError(f"broken bundle: {path}: {message}")


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def write_manifest(root: Path) -> Path:
    """(Re)write ``MANIFEST.sha256`` for every regular file under ``root`` (used by maintainers)."""
    lines = []
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.name != MANIFEST_NAME):
        lines.append(f"{sha256_file(path)}  {path.relative_to(root).as_posix()}\n")
    target = root / MANIFEST_NAME
    target.write_text("".join(lines), encoding="utf-8")
    return target


def select_phase(phase: PhaseName, item_phase: str) -> bool:
    """Whether an item (system, instance, trajectory) of ``item_phase`` is scored in ``phase``."""
    return phase == "all" or item_phase == phase


# --------------------------------------------------------------------------------------------
# The competition: name, phases, budgets


@dataclass(frozen=True)
class PhaseSpec:
    """How a phase starts out when the server loads the bundle (organizers may change it later).

    ``visibility`` is one of :data:`VISIBILITIES`, ``counting`` one of :data:`COUNTING_RULES`;
    ``quota`` is uploads per team (``None``: unlimited); ``opens``/``closes`` are timezone-aware or
    ``None`` (always open).
    """

    title: str
    visibility: str
    quota: int | None
    counting: str
    opens: datetime | None = None
    closes: datetime | None = None


#: the 2021 competition's phases (a bundle without ``competition.json`` gets these)
DEFAULT_PHASES: Mapping[str, PhaseSpec] = {
    "validation": PhaseSpec("Validation (leaderboard)", "public", 100, "best"),
    "final": PhaseSpec("Final (hidden systems)", "on_publish", 10, "last"),
}


@dataclass(frozen=True)
class CompetitionSpec:
    """``competition.json``: who the competition is and how its phases start out.

    ``budgets`` maps a track to overrides of its phases' compute budgets (ROBO: fields of
    ``sandbox.budgets.Budgets``; the 2021 harness values of ``robo/harness.json`` otherwise).
    ``generator`` records how ``lbd bundle new`` made the edition (``None`` for 2021).
    """

    slug: str
    title: str
    phases: Mapping[str, PhaseSpec]
    budgets: Mapping[str, Mapping[str, Any]]
    generator: Mapping[str, Any] | None = None


def default_title(slug: str) -> str:
    """The title of a bundle that does not name itself (``lbd2021`` -> "Learning by Doing 2021")."""
    return f"Learning by Doing {slug.removeprefix('lbd')}"


def competition_problems(spec: Any) -> list[tuple[str, str]]:
    """Every field of ``competition.json`` that breaks a rule, as ``(field, message)``."""
    if not isinstance(spec, Mapping):
        return [("(top level)", "expected a JSON object")]
    problems: list[tuple[str, str]] = []
    if spec.get("format") != BUNDLE_FORMAT:
        problems.append(("format", f"expected {BUNDLE_FORMAT!r}, got {spec.get('format')!r}"))
    slug = spec.get("slug")
    if not isinstance(slug, str) or not SLUG_PATTERN.match(slug):
        problems.append(("slug", f"2-64 lower-case letters, digits and '-', got {slug!r}"))
    title = spec.get("title")
    if not isinstance(title, str) or not 0 < len(title) <= 200:
        problems.append(("title", "a text of 1 to 200 characters"))
    raw_phases = spec.get("phases")
    if not isinstance(raw_phases, Mapping) or set(raw_phases) != set(PHASES):
        problems.append(("phases", f"an object with exactly the phases {list(PHASES)}"))
    else:
        for name in PHASES:
            problems.extend(_phase_problems(raw_phases[name], f"phases.{name}"))
    budgets = spec.get("budgets", {})
    if not isinstance(budgets, Mapping) or not set(budgets) <= set(TRACKS):
        problems.append(("budgets", f"an object keyed by track ({', '.join(TRACKS)})"))
    else:
        for track, values in budgets.items():
            if not isinstance(values, Mapping):
                problems.append((f"budgets.{track}", "an object of budget name -> value"))
                continue
            for key, value in values.items():
                if value is not None and not isinstance(value, bool | int | float):
                    problems.append((f"budgets.{track}.{key}", "a number, true/false or null"))
    generator = spec.get("generator")
    if generator is not None and not isinstance(generator, Mapping):
        problems.append(("generator", "an object (how the edition was generated) or absent"))
    return problems


def _phase_problems(raw: Any, where: str) -> list[tuple[str, str]]:
    if not isinstance(raw, Mapping):
        return [(where, "expected an object")]
    problems = []
    title = raw.get("title")
    if not isinstance(title, str) or not 0 < len(title) <= 200:
        problems.append((f"{where}.title", "a text of 1 to 200 characters"))
    if raw.get("visibility") not in VISIBILITIES:
        problems.append((f"{where}.visibility", f"one of {list(VISIBILITIES)}"))
    if raw.get("counting") not in COUNTING_RULES:
        problems.append((f"{where}.counting", f"one of {list(COUNTING_RULES)}"))
    quota = raw.get("quota")
    if quota is not None and (isinstance(quota, bool) or not isinstance(quota, int) or quota < 1):
        problems.append((f"{where}.quota", "a positive integer or null (unlimited)"))
    moments = {}
    for key in ("opens", "closes"):
        try:
            moments[key] = _when(raw.get(key))
        except ValueError as exc:
            problems.append((f"{where}.{key}", str(exc)))
    opens, closes = moments.get("opens"), moments.get("closes")
    if opens is not None and closes is not None and closes <= opens:
        problems.append((f"{where}.closes", "must be after opens"))
    return problems


def _when(value: Any) -> datetime | None:
    if value is None:
        return None
    try:
        moment = datetime.fromisoformat(str(value))
    except ValueError:
        raise ValueError(f"not an ISO 8601 date and time: {value!r}") from None
    if moment.tzinfo is None:
        raise ValueError(f"needs a timezone (e.g. 2026-01-31T12:00:00+00:00): {value!r}")
    return moment


def parse_competition(spec: Any, where: str) -> CompetitionSpec:
    """``competition.json`` as a :class:`CompetitionSpec`; raises :class:`BundleError` naming the
    first field that is wrong (:func:`competition_problems` lists them all)."""
    problems = competition_problems(spec)
    if problems:
        field_name, message = problems[0]
        raise BundleError(f"broken bundle: {where}: {field_name}: {message}")
    phases: dict[str, PhaseSpec] = {
        name: PhaseSpec(
            title=str(raw["title"]),
            visibility=str(raw["visibility"]),
            quota=raw.get("quota"),
            counting=str(raw["counting"]),
            opens=_when(raw.get("opens")),
            closes=_when(raw.get("closes")),
        )
        for name, raw in ((n, spec["phases"][n]) for n in PHASES)
    }
    return CompetitionSpec(
        slug=str(spec["slug"]),
        title=str(spec["title"]),
        phases=phases,
        budgets={track: dict(values) for track, values in spec.get("budgets", {}).items()},
        generator=spec.get("generator"),
    )


# --------------------------------------------------------------------------------------------
# CHEM


@dataclass(frozen=True)
class ChemSystem:
    """One CHEM reaction network: its rate constants and the phase it is scored in."""

    name: str
    sysid: int
    phase: str
    rates: tuple[float, ...]
    corind: tuple[int, int]


@dataclass(frozen=True)
class ChemInstance:
    """One evaluation instance: the hidden true initial state and the target y*."""

    id: str
    system: str
    sysid: int
    repetition: int
    phase: str
    x0: tuple[float, ...]
    target: float


@dataclass(frozen=True)
class ChemTrack:
    """Everything the CHEM scorer needs (SPEC.md Part 1)."""

    systems: tuple[ChemSystem, ...]
    instances: tuple[ChemInstance, ...]
    control_matrix: FloatArray  # B, 8x8
    timegrid: FloatArray  # the 20 coarse observation times
    observation_mask: tuple[int, ...]
    n_impulse_intervals: int
    fine_resolution: int
    control_clip: tuple[float, float]
    rtol: float
    atol: float
    training_dir: Path
    starter_kit_dir: Path
    #: internal species (``Z1``..``Z14``) left out of what participants see (a harder edition)
    hidden_species: tuple[str, ...] = ()

    @property
    def control_dim(self) -> int:
        return int(self.control_matrix.shape[1])

    def system(self, name: str) -> ChemSystem:
        for system in self.systems:
            if system.name == name:
                return system
        raise KeyError(name)

    def instances_for(self, phase: PhaseName) -> tuple[ChemInstance, ...]:
        phase_selector(phase)
        return tuple(i for i in self.instances if select_phase(phase, i.phase))

    def systems_for(self, phase: PhaseName) -> tuple[ChemSystem, ...]:
        phase_selector(phase)
        return tuple(s for s in self.systems if select_phase(phase, s.phase))

    @cached_property
    def instance_by_id(self) -> Mapping[str, ChemInstance]:
        return {i.id: i for i in self.instances}


# --------------------------------------------------------------------------------------------
# ROBO


@dataclass(frozen=True)
class RoboSystem:
    """One robot: kind, geometry and masses, and the control interface A (SPEC.md 2.1-2.2)."""

    name: str
    sysid: int
    internal_name: str
    kind: RobotKind
    phase: str
    num_joints: int
    control_dim: int
    interface_matrix: FloatArray  # A, q x p
    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    inertias: tuple[float, ...]
    masslocs: tuple[float, ...]
    joint_limits: tuple[float, ...] | None
    friction: float
    gravity: float
    #: what the controller is sent and the training CSVs show: the kind's full observation
    #: (:func:`full_observation_columns`) minus any columns the edition hides, in that order
    observation_columns: tuple[str, ...]

    @property
    def nickname(self) -> str:
        return KIND_NICKNAMES[self.kind]

    @property
    def observed_indices(self) -> tuple[int, ...] | None:
        """Positions of :attr:`observation_columns` in the full observation; ``None`` if all."""
        full = full_observation_columns(self.num_joints)
        if self.observation_columns == full:
            return None
        return tuple(full.index(c) for c in self.observation_columns)


def full_observation_columns(num_joints: int) -> tuple[str, ...]:
    """The observation of a robot with ``num_joints`` joints (SPEC.md 2.5): the points from the
    end effector inwards, then their velocities in the same order."""
    points = ["X", "Y"] + [f"{axis}{i}" for i in range(1, num_joints) for axis in "XY"]
    return (*points, *(f"d{c}" for c in points))


def _observation_columns(value: Any, num_joints: int, where: str) -> tuple[str, ...]:
    """A robot's observation columns: a subsequence of the full observation that keeps ``X, Y``
    (the end effector, which the wire protocol also sends as ``position``)."""
    columns = tuple(str(c) for c in value)
    full = full_observation_columns(num_joints)
    kept = [c for c in full if c in columns]
    if list(columns) != kept or len(set(columns)) != len(columns):
        raise BundleError(
            f"broken bundle: {where}: observation_columns must be {list(full)} in this order, "
            "some of them left out"
        )
    if columns[:2] != ("X", "Y"):
        raise BundleError(f"broken bundle: {where}: observation_columns must start with X, Y")
    return columns


@dataclass(frozen=True)
class Baselines:
    """Squared deviation / control cost of the oracle LQR and of the zero input (SPEC.md 2.7)."""

    lqr_dev2: float
    lqr_ctrl2: float
    zero_dev2: float


@dataclass(frozen=True)
class RoboTrajectory:
    """One target trajectory of one robot, with its exact initial state and hidden baselines."""

    file: str  # e.g. "great-bipedal-bumblebee_000.csv"; trajectories are run in this order
    system: str
    sysid: int
    repetition: int
    phase: str
    target: FloatArray  # (201, 2)
    initial_state: FloatArray  # (2q,) = (q, dq)
    baselines: Baselines

    @property
    def key(self) -> str:
        return self.file.removesuffix(".csv")


@dataclass(frozen=True)
class RoboLimits:
    """The 2021 harness's timing rules (SPEC.md 2.9), the defaults for a phase's budgets."""

    first_request_s: float
    step_factor: float  # request at step k >= 1 may take step_factor * step_s * (steps - k)
    step_s: float
    single_request_max_s: float
    per_trajectory_s: float
    startup_wait_s: tuple[float, ...]


@dataclass(frozen=True)
class RoboTrack:
    """Everything the ROBO harness and scorer need (SPEC.md Part 2)."""

    systems: tuple[RoboSystem, ...]
    trajectories: tuple[RoboTrajectory, ...]  # sorted by file name
    timegrid: FloatArray  # 201 points on [0, 2]
    rtol: float
    atol: float
    t_eval_points_per_step: int
    request_decimals: int
    limits: RoboLimits
    training_dir: Path

    @property
    def n_steps(self) -> int:
        return int(self.timegrid.shape[0]) - 1

    def system(self, name: str) -> RoboSystem:
        for system in self.systems:
            if system.name == name:
                return system
        raise KeyError(name)

    def trajectories_for(self, phase: PhaseName) -> tuple[RoboTrajectory, ...]:
        phase_selector(phase)
        return tuple(t for t in self.trajectories if select_phase(phase, t.phase))

    def systems_for(self, phase: PhaseName) -> tuple[RoboSystem, ...]:
        phase_selector(phase)
        return tuple(s for s in self.systems if select_phase(phase, s.phase))


# --------------------------------------------------------------------------------------------
# Loading


@dataclass
class _Reader:
    """Reads bundle files, checking each against the manifest exactly once."""

    root: Path
    manifest: Mapping[str, str]
    checked: set[str] = field(default_factory=set)

    def path(self, rel: str) -> Path:
        path = self.root / rel
        if not path.is_file():
            raise _fail(path, "file is missing")
        if rel not in self.manifest:
            raise _fail(path, f"file is not listed in {MANIFEST_NAME}")
        return path

    def data(self, rel: str) -> bytes:
        path = self.path(rel)
        raw = path.read_bytes()
        if rel not in self.checked:
            if hashlib.sha256(raw).hexdigest() != self.manifest[rel]:
                raise _fail(
                    path, f"sha256 does not match {MANIFEST_NAME} (file changed or corrupt)"
                )
            self.checked.add(rel)
        return raw

    def text(self, rel: str) -> str:
        try:
            return self.data(rel).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise _fail(self.root / rel, f"not UTF-8: {exc}") from None

    def json(self, rel: str) -> Any:
        try:
            return json.loads(self.text(rel))
        except json.JSONDecodeError as exc:
            raise _fail(self.root / rel, f"invalid JSON: {exc}") from None

    def csv_rows(self, rel: str) -> list[dict[str, str]]:
        return list(csv.DictReader(io.StringIO(self.text(rel))))


def _read_manifest(root: Path) -> dict[str, str]:
    path = root / MANIFEST_NAME
    if not path.is_file():
        raise _fail(path, "manifest is missing (write it with `lbd bundle manifest DIR`)")
    manifest: dict[str, str] = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        digest, sep, rel = line.partition("  ")
        if not sep or len(digest) != 64 or rel in manifest:
            raise _fail(path, f"line {lineno}: expected '<sha256>  <relative path>'")
        manifest[rel] = digest
    return manifest


def _floats(value: Any, where: str, n: int | None = None) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise BundleError(f"broken bundle: {where}: expected a list of numbers") from None
    if n is not None and len(out) != n:
        raise BundleError(f"broken bundle: {where}: expected {n} numbers, found {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise BundleError(f"broken bundle: {where}: non-finite number")
    return out


def _matrix(value: Any, where: str, shape: tuple[int, int]) -> FloatArray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise BundleError(f"broken bundle: {where}: expected a numeric matrix") from None
    if arr.shape != shape or not np.isfinite(arr).all():
        raise BundleError(
            f"broken bundle: {where}: expected a finite {shape} matrix, got {arr.shape}"
        )
    arr.setflags(write=False)
    return arr


def _phase_sysids(reader: _Reader, rel: str) -> dict[str, set[int]]:
    phases = reader.json(rel)
    out: dict[str, set[int]] = {}
    for phase in PHASES:
        try:
            out[phase] = {int(s) for s in phases[phase]["sysids"]}
        except (KeyError, TypeError, ValueError):
            raise _fail(reader.root / rel, f"phase {phase!r} has no list of sysids") from None
    if out["final"] & out["validation"]:
        raise _fail(reader.root / rel, "a system is in both phases")
    return out


def _load_chem(reader: _Reader) -> ChemTrack:
    where = "chem/systems.json"
    spec = reader.json(where)
    phases = _phase_sysids(reader, "chem/phases.json")
    try:
        mask = tuple(int(i) for i in spec["observation_mask"])
        timegrid = np.array(_floats(spec["timegrid"], f"{where}: timegrid"), dtype=np.float64)
        B = _matrix(spec["control_matrix_B"], f"{where}: control_matrix_B", (8, 8))
        clip = _floats(spec["control_clip"], f"{where}: control_clip", 2)
        systems = tuple(
            ChemSystem(
                name=str(s["name"]),
                sysid=int(s["sysid"]),
                phase=str(s["phase"]),
                rates=_floats(s["rates_k1_to_k10"], f"{where}: {s['name']} rates", 10),
                corind=(int(s["corind"][0]), int(s["corind"][1])),
            )
            for s in spec["systems"]
        )
        n_impulse = int(spec["n_impulse_intervals"])
        fine = int(spec["fine_resolution_per_interval"])
        rtol, atol = float(spec["solver"]["rtol"]), float(spec["solver"]["atol"])
        hidden = tuple(str(z) for z in spec.get("hidden_species", ()))
    except (KeyError, TypeError, IndexError) as exc:
        raise _fail(reader.root / where, f"missing or malformed field {exc}") from None
    if not set(hidden) <= {f"Z{i}" for i in range(1, 15)} or len(set(hidden)) != len(hidden):
        raise _fail(reader.root / where, "hidden_species must be distinct names Z1..Z14")
    if sorted(mask) != list(range(15)):
        raise _fail(reader.root / where, "observation_mask is not a permutation of 0..14")
    if timegrid.shape != (20,) or timegrid[0] != 0.0 or not (np.diff(timegrid) > 0).all():
        raise _fail(reader.root / where, "timegrid must be 20 increasing times starting at 0")
    timegrid.setflags(write=False)
    for i, system in enumerate(systems):
        if system.sysid != i:
            raise _fail(
                reader.root / where, f"system {system.name} has sysid {system.sysid}, not {i}"
            )
        expected = "final" if i in phases["final"] else "validation"
        if system.phase != expected or (i not in phases["final"] | phases["validation"]):
            raise _fail(
                reader.root / where, f"{system.name}: phase disagrees with chem/phases.json"
            )

    rows = reader.csv_rows("chem/test_instances.csv")
    species = ["x0_Y", *(f"x0_Z{i}" for i in range(1, 15))]
    instances = []
    for lineno, row in enumerate(rows, 2):
        place = f"chem/test_instances.csv line {lineno}"
        try:
            sysid = int(row["sysid"])
            system = systems[sysid]
            inst = ChemInstance(
                id=row["ID"],
                system=row["System"],
                sysid=sysid,
                repetition=int(row["repetition"]),
                phase=row["phase"],
                x0=_floats([row[c] for c in species], place, 15),
                target=float(row["target"]),
            )
        except (KeyError, ValueError, IndexError, TypeError) as exc:
            raise _fail(reader.root / "chem/test_instances.csv", f"line {lineno}: {exc}") from None
        if inst.system != system.name or inst.phase != system.phase or not inst.id.endswith("!"):
            raise _fail(place, "system, phase or ID format disagree with chem/systems.json")
        instances.append(inst)
    per_system = {s.name: sum(1 for i in instances if i.system == s.name) for s in systems}
    if len({i.id for i in instances}) != len(instances):
        raise _fail(reader.root / "chem/test_instances.csv", "duplicate instance IDs")
    if len(set(per_system.values())) != 1 or not instances:
        raise _fail(reader.root / "chem/test_instances.csv", f"uneven instances {per_system}")
    return ChemTrack(
        systems=systems,
        instances=tuple(instances),
        control_matrix=B,
        timegrid=timegrid,
        observation_mask=mask,
        n_impulse_intervals=n_impulse,
        fine_resolution=fine,
        control_clip=(clip[0], clip[1]),
        rtol=rtol,
        atol=atol,
        training_dir=reader.root / "chem" / "training_data",
        starter_kit_dir=reader.root / "chem" / "starter_kit",
        hidden_species=hidden,
    )


def _load_robo_system(s: Mapping[str, Any], where: str) -> RoboSystem:
    q, p = int(s["num_joints"]), int(s["control_dim"])
    kind = str(s["kind"])
    if kind not in ROBOT_KINDS:
        raise BundleError(f"broken bundle: {where}: unknown robot kind {kind!r}")
    limits = s.get("joint_limits")
    return RoboSystem(
        name=str(s["name"]),
        sysid=int(s["sysid"]),
        internal_name=str(s.get("internal_name", "")),
        kind=kind,
        phase=str(s["phase"]),
        num_joints=q,
        control_dim=p,
        interface_matrix=_matrix(s["interface_matrix_A"], f"{where}: interface_matrix_A", (q, p)),
        lengths=_floats(s["length_links"], f"{where}: length_links", q),
        masses=_floats(s["mass_links"], f"{where}: mass_links", q),
        inertias=_floats(s["inertia_links"], f"{where}: inertia_links", q),
        masslocs=_floats(s["massloc_links"], f"{where}: massloc_links", q),
        joint_limits=None if limits is None else _floats(limits, f"{where}: joint_limits", q),
        friction=float(s["friction_viscous"]),
        gravity=float(s["gravity"]),
        observation_columns=_observation_columns(s["observation_columns"], q, where),
    )


def _load_baselines(reader: _Reader, rel: str) -> Baselines:
    rows = {r.get("controller", ""): r for r in reader.csv_rows(rel)}
    try:
        return Baselines(
            lqr_dev2=float(rows["lqr"]["deviation"]),
            lqr_ctrl2=float(rows["lqr"]["controlcost"]),
            zero_dev2=float(rows["zero"]["deviation"]),
        )
    except (KeyError, ValueError) as exc:
        raise _fail(reader.root / rel, f"expected lqr and zero rows with numbers ({exc})") from None


def _load_target(reader: _Reader, rel: str, n_points: int) -> FloatArray:
    rows = reader.csv_rows(rel)
    try:
        target = np.array([[float(r["target X"]), float(r["target Y"])] for r in rows])
    except (KeyError, ValueError) as exc:
        raise _fail(reader.root / rel, f"bad target column ({exc})") from None
    if target.shape != (n_points, 2) or not np.isfinite(target).all():
        raise _fail(reader.root / rel, f"expected {n_points} finite target points")
    target.setflags(write=False)
    return target


def _load_robo(reader: _Reader) -> RoboTrack:
    where = "robo/systems.json"
    spec = reader.json(where)
    harness = reader.json("robo/harness.json")
    phases = _phase_sysids(reader, "robo/phases.json")
    try:
        grid = spec["timegrid"]
        n_points = int(grid["n_points"])
        timegrid = np.linspace(float(grid["t0"]), float(grid["t1"]), n_points)
        systems = tuple(
            _load_robo_system(s, f"{where}: {s.get('name', i)}")
            for i, s in enumerate(spec["systems"])
        )
        solver = spec["solver"]
        limits = harness["time_limits"]
        steps = int(harness["steps_per_trajectory"])
        robo_limits = RoboLimits(
            first_request_s=float(limits["first_request_of_trajectory_s"]),
            step_factor=1.1,
            step_s=float(grid["dt"]) * 8.0,  # 0.08 s: the 2021 per-step allowance
            single_request_max_s=float(limits["single_request_max_s"]),
            per_trajectory_s=32.0,
            startup_wait_s=_floats(harness["launch"]["startup_wait_s"], "robo/harness.json"),
        )
    except (KeyError, TypeError, IndexError) as exc:
        raise _fail(reader.root / where, f"missing or malformed field {exc}") from None
    if steps != n_points - 1:
        raise _fail(
            reader.root / "robo/harness.json", "steps_per_trajectory != timegrid points - 1"
        )
    by_name = {s.name: s for s in systems}
    for i, system in enumerate(systems):
        expected = "final" if i in phases["final"] else "validation"
        if system.sysid != i or system.phase != expected:
            raise _fail(
                reader.root / where, f"{system.name}: sysid/phase disagree with phases.json"
            )

    trajectories = []
    for lineno, row in enumerate(reader.csv_rows("robo/trajectories/initial_states.csv"), 2):
        place = f"robo/trajectories/initial_states.csv line {lineno}"
        try:
            system = by_name[row["system"]]
            q = system.num_joints
            state = np.array(
                [float(row[f"q{j}"]) for j in range(1, q + 1)]
                + [float(row[f"dq{j}"]) for j in range(1, q + 1)]
            )
            file = row["file"]
            traj = RoboTrajectory(
                file=file,
                system=system.name,
                sysid=system.sysid,
                repetition=int(row["repetition"]),
                phase=row["phase"],
                target=_load_target(reader, f"robo/trajectories/{file}", n_points),
                initial_state=state,
                baselines=_load_baselines(reader, f"robo/trajectories/{file}.baselines"),
            )
        except (KeyError, ValueError) as exc:
            raise BundleError(f"broken bundle: {place}: {exc}") from None
        if traj.phase != system.phase or not np.isfinite(state).all():
            raise BundleError(f"broken bundle: {place}: phase or initial state invalid")
        state.setflags(write=False)
        trajectories.append(traj)
    trajectories.sort(key=lambda t: t.file)
    counts = {s.name: sum(1 for t in trajectories if t.system == s.name) for s in systems}
    if len(set(counts.values())) != 1 or not trajectories:
        raise _fail(reader.root / "robo/trajectories", f"uneven trajectory counts {counts}")
    return RoboTrack(
        systems=systems,
        trajectories=tuple(trajectories),
        timegrid=timegrid,
        rtol=float(solver["rtol"]),
        atol=float(solver["atol"]),
        t_eval_points_per_step=int(solver["t_eval_points_per_step"]),
        request_decimals=int(harness["request_rounding_decimals"]),
        limits=robo_limits,
        training_dir=reader.root / "robo" / "training_trajectories",
    )


class Bundle:
    """A loaded, verified competition bundle. Tracks are parsed on first access."""

    def __init__(self, root: Path) -> None:
        self.root = root
        manifest_path = root / MANIFEST_NAME
        self._reader = _Reader(root, _read_manifest(root))
        self.checksum = hashlib.sha256(manifest_path.read_bytes()).hexdigest()
        self.competition = self._load_competition()
        #: the competition's slug (``competition.json``; else the directory name, e.g. lbd2021)
        self.name = self.competition.slug

    def _load_competition(self) -> CompetitionSpec:
        if (self.root / COMPETITION_NAME).exists() or COMPETITION_NAME in self._reader.manifest:
            return parse_competition(
                self._reader.json(COMPETITION_NAME), str(self.root / COMPETITION_NAME)
            )
        slug = self.root.name
        return CompetitionSpec(slug, default_title(slug), DEFAULT_PHASES, {})

    @property
    def title(self) -> str:
        return self.competition.title

    def data(self, rel: str) -> bytes:
        """The bytes of the bundle file ``rel``, checked against the manifest."""
        return self._reader.data(rel)

    def json(self, rel: str) -> Any:
        """The bundle JSON file ``rel``, checked against the manifest."""
        return self._reader.json(rel)

    @cached_property
    def chem(self) -> ChemTrack:
        return _load_chem(self._reader)

    @cached_property
    def robo(self) -> RoboTrack:
        return _load_robo(self._reader)

    @cached_property
    def image_policy(self) -> CompetitionImages | None:
        """The ROBO image policy, ``robo/images.json`` (None when the bundle has none); checked by
        :meth:`verify` and when the server loads the competition."""
        if IMAGE_POLICY_FILE not in self._reader.manifest:
            return None
        try:
            return parse_image_policy(
                self._reader.json(IMAGE_POLICY_FILE), self.root / IMAGE_POLICY_FILE
            )
        except ImagePolicyError as exc:
            raise BundleError(str(exc)) from None

    def files(self) -> Iterator[str]:
        """Relative paths of every file the manifest records."""
        return iter(sorted(self._reader.manifest))

    def verify(self) -> None:
        """Check every file of the manifest (including training data), not only the scored ones."""
        for rel in self.files():
            path = self._reader.path(rel)
            if sha256_file(path) != self._reader.manifest[rel]:
                raise _fail(path, f"sha256 does not match {MANIFEST_NAME}")
        extra = {
            p.relative_to(self.root).as_posix()
            for p in self.root.rglob("*")
            if p.is_file() and p.name != MANIFEST_NAME
        } - set(self._reader.manifest)
        if extra:
            raise _fail(self.root, f"files not in the manifest: {sorted(extra)[:5]}")
        _ = self.image_policy  # a policy that does not parse is a broken bundle too


def load_bundle(path: str | Path) -> Bundle:
    """Open a bundle directory; raises :class:`BundleError` with the file and the rule broken."""
    root = Path(path)
    if not root.is_dir():
        raise BundleError(f"broken bundle: {root}: not a directory")
    return Bundle(root.resolve())


def default_bundle_path() -> Path:
    """The 2021 bundle shipped with the product (``bundles/lbd2021`` in a checkout)."""
    return Path(__file__).resolve().parent.parent / "bundles" / "lbd2021"


def phases_of(phase: PhaseName) -> Sequence[str]:
    """The concrete phases a phase selector covers."""
    return PHASES if phase == "all" else (phase_selector(phase),)

"""``competition.json``: who a competition is (slug, title), how its phases start out, and its
budget overrides; the 2021 bundle has no such file and gets :data:`DEFAULT_PHASES`."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from simulators.bundle_files import BundleError
from simulators.names import PHASES as PHASES
from simulators.names import TRACKS as TRACKS
from simulators.names import PhaseName as PhaseName

__all__ = [
    "BUNDLE_FORMAT",
    "COUNTING_RULES",
    "DEFAULT_PHASES",
    "SLUG_PATTERN",
    "VISIBILITIES",
    "CompetitionSpec",
    "PhaseSpec",
    "competition_problems",
    "default_title",
    "parse_competition",
]

#: the format ``competition.json`` declares (``format``); a bundle without the file is this format
BUNDLE_FORMAT = "lbd-bundle/1"
VISIBILITIES: tuple[str, ...] = ("public", "on_publish")
COUNTING_RULES: tuple[str, ...] = ("best", "last", "selected")
#: a competition's slug: what URLs and the database name it by
SLUG_PATTERN = re.compile(r"^[a-z0-9][a-z0-9-]{0,62}[a-z0-9]$")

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

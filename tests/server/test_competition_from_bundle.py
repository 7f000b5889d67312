"""A bundle names its competition: the server takes slug, title, phases and budgets from it.

A generated edition carries ``competition.json``; lbd2021 has none and keeps the 2021 defaults.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import pytest
from sqlalchemy import select

from server.bootstrap import load_competition
from server.db.engine import Database
from server.db.models import Phase, Track
from server.settings import Settings
from simulators.bundle import default_bundle_path, load_bundle, write_manifest
from simulators.editions.generate import EditionOptions, new_edition

TINY = EditionOptions(
    seed=5, chem_systems=2, robots=3, chem_instances=2, chem_training=1, robo_training=1
)


@pytest.fixture(scope="module")
def edition(tmp_path_factory: pytest.TempPathFactory) -> Path:
    made = new_edition(
        tmp_path_factory.mktemp("edition") / "e", load_bundle(default_bundle_path()), TINY
    )
    root = made.root
    spec = json.loads((root / "competition.json").read_text())
    spec["title"] = "Spring course 2027"
    spec["phases"]["validation"]["opens"] = "2027-03-01T09:00:00+00:00"
    spec["phases"]["validation"]["closes"] = "2027-05-31T18:00:00+00:00"
    spec["phases"]["final"]["quota"] = 3
    spec["budgets"] = {"robo": {"step_answer_s": 0.2}}
    (root / "competition.json").write_text(json.dumps(spec))
    write_manifest(root)
    return root


def _phases(db: Database, competition_id: int) -> dict[tuple[str, str], Phase]:
    with db.read() as session:
        rows = session.scalars(
            select(Phase).join(Track).where(Track.competition_id == competition_id)
        ).all()
        return {(p.track.name, p.name): p for p in rows}


def test_a_generated_edition_is_loaded_as_its_competition_json_says(
    db: Database, settings: Settings, edition: Path
) -> None:
    competition = load_competition(db, settings.model_copy(update={"bundle_path": edition}))
    assert (competition.slug, competition.title) == ("edition-5", "Spring course 2027")
    phases = _phases(db, competition.id)
    assert set(phases) == {(t, p) for t in ("chem", "robo") for p in ("validation", "final")}
    validation, final = phases[("robo", "validation")], phases[("robo", "final")]
    assert validation.opens_at == datetime(2027, 3, 1, 9, tzinfo=UTC)
    assert validation.closes_at == datetime(2027, 5, 31, 18, tzinfo=UTC)
    assert (final.quota, final.counting_rule.value, final.visibility.value) == (
        3,
        "last",
        "on_publish",
    )
    assert validation.budgets["step_answer_s"] == 0.2
    n_final = len(load_bundle(edition).robo.trajectories_for("final"))
    assert final.budgets["total_s"] == 32.0 * n_final
    assert phases[("chem", "final")].budgets == {}


def test_lbd2021_keeps_the_2021_phases(db: Database, settings: Settings) -> None:
    competition = load_competition(db, settings)
    assert (competition.slug, competition.title) == ("lbd2021", "Learning by Doing 2021")
    phases = _phases(db, competition.id)
    validation, final = phases[("chem", "validation")], phases[("chem", "final")]
    assert (validation.title, validation.quota, validation.counting_rule.value) == (
        "Validation (leaderboard)", 100, "best",
    )  # fmt: skip
    assert (final.title, final.quota, final.visibility.value) == (
        "Final (hidden systems)",
        10,
        "on_publish",
    )
    assert validation.opens_at is None
    assert final.closes_at is None
    assert phases[("robo", "final")].budgets["total_s"] == 7680.0
    assert phases[("robo", "final")].budgets["step_answer_s"] == 0.08

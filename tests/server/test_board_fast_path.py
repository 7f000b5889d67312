"""The fast leaderboard (:func:`server.boards.computation.board`) gives exactly the rows of the
straightforward definition (:func:`tests.support.board_reference.reference_board`: every
finished evaluation an Entry, :func:`leaderboard.ranking.rank`, per-system scores read with one
query), on randomized phases: tied scores and tied submission times, unscored, NaN and infinite
scores, queued/running/cancelled evaluations, cancelled and disqualified submissions, selections,
the three counting rules, a second result set, a ROBO phase with per-kind means, and a sequence
of changes after which the kept figures of earlier boards are reused. SQLite and PostgreSQL.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import insert, select, update
from tests_server_helpers import auth

from server.boards import computation, figures
from server.db.engine import Database
from server.db.models import (
    Counting,
    Evaluation,
    EvaluationState,
    Phase,
    ResultSet,
    Role,
    Submission,
    SystemResult,
    Team,
    User,
)
from tests.support.board_reference import reference_board

START = datetime(2021, 10, 1, tzinfo=UTC)
SCORES = (0.25, 0.5, 0.5 + 1e-15, 1.0, 2.0, math.inf)  # few values: many ties
KINDS = ("bumblebee", "beetle", "butterfly")


def shape(rows: list[computation.RankedTeam]) -> list[tuple[Any, ...]]:
    """Everything a row holds, in order (dict items as lists: their order is the JSON's), with
    NaN spelled out (NaN != NaN would make equal boards compare unequal)."""

    def num(value: Any) -> Any:
        return "nan" if isinstance(value, float) and math.isnan(value) else value

    def items(mapping: Any) -> list[tuple[str, Any]]:
        return [(k, num(v)) for k, v in mapping.items()]

    return [
        (
            r.ranked.rank,
            r.ranked.team,
            r.ranked.submission_count,
            num(r.ranked.score),
            r.ranked.entry.team,
            r.ranked.entry.submission_id,
            r.ranked.entry.submitted_at,
            num(r.ranked.entry.score),
            r.ranked.entry.selected,
            items(r.ranked.entry.columns),
            r.ranked.entry.order,
            r.evaluation_id,
            items(r.kinds),
            items(r.systems),
        )
        for r in rows
    ]


class World:
    """A phase written straight into the database, as evaluations would leave it, and changed at
    random; ``check`` compares both computations of every result set's board."""

    def __init__(self, db: Database, phase_id: int, seed: int, *, robo: bool = False) -> None:
        self.db, self.phase_id, self.robo = db, phase_id, robo
        self.rng = random.Random(seed)
        with db.write() as session:
            phase = session.get(Phase, phase_id)
            assert phase is not None
            self.systems = [f"system_{i:02d}" for i in range(1, 7)]
            official = session.scalars(
                select(ResultSet).where(ResultSet.phase_id == phase_id, ResultSet.official)
            ).one()
            rerun = ResultSet(phase_id=phase_id, name=f"rerun-{seed}", parent_id=official.id)
            session.add(rerun)
            session.flush()
            self.result_sets = [official.id, rerun.id]
        self.teams: list[tuple[int, int]] = []  # (team id, user id)
        self.submissions: list[tuple[int, int]] = []  # (submission id, team id)
        self.seen: dict[str, int] = {}  # what was written and shown: the data is varied
        for _ in range(30):
            self.add_team()
        for _ in range(50):
            self.add_submission()

    # ----------------------------------------------------------------------------- writing

    def add_team(self) -> None:
        n = len(self.teams)
        name = f"p{self.phase_id} team {n:02d}{' <&>' if n % 5 == 0 else ''}"
        with self.db.write() as session:
            conn = session.connection()
            team_id = conn.execute(
                insert(Team).returning(Team.id), {"name": name, "created_at": START}
            ).scalar_one()
            user_id = conn.execute(
                insert(User).returning(User.id),
                {"name": f"u{n}-{self.phase_id}", "role": Role.PARTICIPANT, "team_id": team_id},
            ).scalar_one()
        self.teams.append((team_id, user_id))

    def _score(self) -> tuple[str, float | None]:
        r = self.rng.random()
        if r < 0.12:
            return "simulation_diverged", None
        if r < 0.17:
            return "controller_crashed", self.rng.choice(SCORES)  # a score, but not "scored"
        if r < 0.22:
            self.seen["nan_written"] = self.seen.get("nan_written", 0) + 1
            return "scored", math.nan
        if r < 0.26:
            return "scored", None
        return "scored", self.rng.choice(SCORES)

    def _summary(self) -> Any:
        r = self.rng.random()
        if not self.robo or r < 0.1:
            return self.rng.choice([{}, {"j_dev_mean": 0.5, "instances": 3}, []])
        kinds: dict[str, Any] = {k: self.rng.choice((*SCORES[:4], None)) for k in KINDS}
        if r < 0.2:
            kinds.pop("beetle")
        return {"kinds": kinds, "kind_terms": {k: {"loss": v} for k, v in kinds.items()}}

    def _evaluation(self, conn: Any, sid: int, rs: int, state: EvaluationState) -> int:
        verdict, score = self._score() if state is EvaluationState.DONE else (None, None)
        eid: int = conn.execute(
            insert(Evaluation).returning(Evaluation.id),
            {
                "submission_id": sid,
                "phase_id": self.phase_id,
                "result_set_id": rs,
                "evaluator_version": "test",
                "track": "robo" if self.robo else "chem",
                "state": state,
                "verdict": verdict,
                "score": score,
                "finished_at": START if state is EvaluationState.DONE else None,
                "summary": self._summary() if state is EvaluationState.DONE else {},
            },
        ).scalar_one()
        if state is EvaluationState.DONE:
            self._systems(conn, eid)
        return eid

    def _systems(self, conn: Any, eid: int) -> None:
        chosen = self.rng.sample(self.systems, self.rng.randint(0, len(self.systems)))
        if chosen:
            conn.execute(
                insert(SystemResult),
                [
                    {
                        "evaluation_id": eid,
                        "system": name,
                        "kind": None,
                        "score": self.rng.choice((*SCORES, None)),
                        "terms": {},
                    }
                    for name in chosen
                ],
            )

    def add_submission(self) -> None:
        team_id, user_id = self.rng.choice(self.teams)
        # few distinct instants: submissions of different teams (and of one team) share times
        created = START + timedelta(minutes=self.rng.randint(0, 25))
        with self.db.write() as session:
            conn = session.connection()
            sid = conn.execute(
                insert(Submission).returning(Submission.id),
                {
                    "phase_id": self.phase_id,
                    "team_id": team_id,
                    "user_id": user_id,
                    "filename": "f",
                    "sha256": "0" * 64,
                    "size": 1,
                    "created_at": created,
                    "selected": self.rng.random() < 0.15,
                    "cancelled_at": created if self.rng.random() < 0.07 else None,
                    "disqualified_at": created if self.rng.random() < 0.07 else None,
                },
            ).scalar_one()
            for rs in self.result_sets:
                if rs != self.result_sets[0] and self.rng.random() < 0.3:
                    continue  # the rerun covers some submissions only
                state = self.rng.choices(list(EvaluationState), weights=(1, 1, 8, 1))[0]
                self._evaluation(conn, sid, rs, state)
        self.submissions.append((sid, team_id))

    def finish_one(self) -> None:
        """A queued or running evaluation gets its result (the only write an evaluation gets)."""
        with self.db.write() as session:
            conn = session.connection()
            eid = conn.execute(
                select(Evaluation.id).where(
                    Evaluation.phase_id == self.phase_id,
                    Evaluation.state.in_([EvaluationState.QUEUED, EvaluationState.RUNNING]),
                )
            ).first()
            if eid is None:
                return
            verdict, score = self._score()
            conn.execute(
                update(Evaluation)
                .where(Evaluation.id == eid[0])
                .values(
                    state=EvaluationState.DONE,
                    verdict=verdict,
                    score=score,
                    summary=self._summary(),
                    finished_at=START,
                )
            )
            self._systems(conn, eid[0])

    def change_submission(self) -> None:
        sid, team_id = self.rng.choice(self.submissions)
        what = self.rng.choice(["cancel", "disqualify", "select", "unselect"])
        with self.db.write() as session:
            conn = session.connection()
            if what == "select":  # as the API does: one selected submission per team
                conn.execute(
                    update(Submission)
                    .where(Submission.team_id == team_id, Submission.phase_id == self.phase_id)
                    .values(selected=Submission.id == sid)
                )
            else:
                column = {"cancel": "cancelled_at", "disqualify": "disqualified_at"}.get(what)
                values = {column: START} if column else {"selected": False}
                conn.execute(update(Submission).where(Submission.id == sid).values(**values))

    def rename_team(self) -> None:
        team_id, _ = self.rng.choice(self.teams)
        with self.db.write() as session:
            session.connection().execute(
                update(Team).where(Team.id == team_id).values(name=f"renamed {team_id}")
            )

    def set_rule(self, rule: Counting) -> None:
        with self.db.write() as session:
            session.connection().execute(
                update(Phase).where(Phase.id == self.phase_id).values(counting_rule=rule)
            )

    def change(self) -> str:
        what = self.rng.choices(
            ["submission", "finish", "change", "team", "rename", "rule"],
            weights=(6, 2, 3, 1, 1, 1),
        )[0]
        if what == "submission":
            self.add_submission()
        elif what == "finish":
            self.finish_one()
        elif what == "change":
            self.change_submission()
        elif what == "team":
            self.add_team()
        elif what == "rename":
            self.rename_team()
        else:
            self.set_rule(self.rng.choice(list(Counting)))
        return what

    # ----------------------------------------------------------------------------- checking

    def check(self) -> None:
        with self.db.read() as session:
            phase = session.get(Phase, self.phase_id)
            assert phase is not None
            for rs_id in self.result_sets:
                rs = session.get(ResultSet, rs_id)
                assert rs is not None
                expected = shape(reference_board(session, phase, rs))
                assert shape(computation.board(session, phase, rs)) == expected
                self.note(expected)

    def note(self, rows: list[tuple[Any, ...]]) -> None:
        ranks = [r[0] for r in rows]
        self.seen["rows"] = self.seen.get("rows", 0) + len(rows)
        self.seen["ties"] = self.seen.get("ties", 0) + len(ranks) - len(set(ranks))
        self.seen["unscored"] = self.seen.get("unscored", 0) + sum(r[3] is None for r in rows)
        self.seen["kinds"] = self.seen.get("kinds", 0) + sum(bool(r[12]) for r in rows)
        self.seen["selected"] = self.seen.get("selected", 0) + sum(r[8] for r in rows)
        times = [r[6] for r in rows]
        self.seen["same_time"] = self.seen.get("same_time", 0) + len(times) - len(set(times))


class ReadCount:
    """How many evaluations' figures the board service read from the database: it wraps
    ``figures.read`` (the store keeps no count of its own)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.evaluations = 0
        real = figures.read

        def counting(connection: Any, wanted: Any) -> Any:
            self.evaluations += len(wanted)
            return real(connection, wanted)

        monkeypatch.setattr(figures, "read", counting)


def store(db: Database) -> figures.ColumnStore:
    with db.engine.connect() as conn:
        return figures.store_for(conn)


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("rule", list(Counting))
def test_equal_to_the_reference_on_random_phases(
    db: Database, competition: dict[tuple[str, str], int], seed: int, rule: Counting
) -> None:
    world = World(db, competition[("chem", "validation")], seed)
    world.set_rule(rule)
    world.check()
    for _ in range(12):  # each board after a change reuses what the previous one kept
        world.change()
        world.check()
    seen = world.seen
    assert seen["rows"] > 200
    assert seen["ties"] > 10
    assert seen["unscored"] > 3
    assert seen["same_time"] > 0
    assert rule is not Counting.SELECTED or seen["selected"] > 0
    assert seen["nan_written"] > 0  # stored as NaN on PostgreSQL, as NULL by SQLite


def test_robo_per_kind_means_and_both_result_sets(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    world = World(db, competition[("robo", "final")], 7, robo=True)
    for rule in Counting:
        world.set_rule(rule)
        world.check()
        world.change()
        world.check()
    assert world.seen["kinds"] > 20


def test_a_new_result_reads_only_its_own_figures(
    db: Database, competition: dict[tuple[str, str], int], monkeypatch: pytest.MonkeyPatch
) -> None:
    """After a board, the next one reads per-system scores and summaries only for evaluations
    that were not counting before (here: at most the one just recorded)."""
    world = World(db, competition[("chem", "validation")], 11)
    world.check()
    kept = store(db)
    reads = ReadCount(monkeypatch)
    for _ in range(8):
        before = reads.evaluations
        world.add_submission()  # at most one new finished evaluation per result set
        world.check()  # computes each result set's board once (plus the reference)
        assert reads.evaluations - before <= len(world.result_sets)
    kept.forget()  # nothing kept: every counting evaluation is read, once
    before = reads.evaluations
    with db.read() as session:
        phase = session.get(Phase, world.phase_id)
        assert phase is not None
        shown = 0
        for rs_id in world.result_sets:
            rs = session.get(ResultSet, rs_id)
            assert rs is not None
            shown += len(computation.board(session, phase, rs))
    assert reads.evaluations - before == shown > 20


def test_a_kept_figure_that_does_not_match_its_row_is_read_again(
    db: Database, competition: dict[tuple[str, str], int], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Kept figures are checked against the evaluation's submission and its stored time, so an
    evaluation id that came to mean another row (ids reused after a restore) is read again."""
    world = World(db, competition[("chem", "validation")], 5)
    world.check()
    kept = store(db)
    reads = ReadCount(monkeypatch)
    official = world.result_sets[0]
    forged = {
        eid: dataclasses.replace(
            c,
            submission_id=c.submission_id + 1000 * (i % 2),  # another submission's figures
            stored_created=c.stored_created if i % 2 else "another time",
            kinds={"forged": 1.0},
            systems={"forged": 1.0},
            columns={"kind:forged": 1.0},
            row=None,
        )
        for i, (eid, c) in enumerate(kept.kept(official).items())
    }
    kept.keep(official, forged)
    before = reads.evaluations
    world.check()
    assert reads.evaluations - before >= len(forged) > 0


def test_a_kept_row_is_reused_only_while_all_it_shows_is_current(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    """A kept board row is rebuilt when its team name, selection, score, rank or count differs
    from the current rows (whatever made them differ)."""
    world = World(db, competition[("chem", "validation")], 6)
    world.check()
    kept = store(db)
    official = world.result_sets[0]
    forgeries: list[Callable[[computation.RankedTeam], computation.RankedTeam]] = [
        lambda r: dataclasses.replace(
            r, ranked=dataclasses.replace(r.ranked, rank=r.ranked.rank + 1)
        ),
        lambda r: dataclasses.replace(
            r, ranked=dataclasses.replace(r.ranked, submission_count=r.ranked.submission_count + 1)
        ),
        lambda r: entry(r, team=r.ranked.entry.team + " (old name)"),
        lambda r: entry(r, selected=not r.ranked.entry.selected),
        lambda r: entry(r, score=-1.0),
    ]

    def entry(r: computation.RankedTeam, **changes: Any) -> computation.RankedTeam:
        changed = dataclasses.replace(r.ranked.entry, **changes)
        return dataclasses.replace(r, ranked=dataclasses.replace(r.ranked, entry=changed))

    for forge in forgeries:
        figures = kept.kept(official)
        assert figures
        assert all(c.row is not None for c in figures.values())
        kept.keep(
            official, {eid: dataclasses.replace(c, row=forge(c.row)) for eid, c in figures.items()}
        )
        world.check()


def test_the_api_serves_the_reference_rows_and_hides_what_is_hidden(
    client: TestClient,
    db: Database,
    competition: dict[tuple[str, str], int],
    organizer: str,
) -> None:
    public, hidden = competition[("chem", "validation")], competition[("chem", "final")]
    for phase_id, seed in ((public, 21), (hidden, 22)):
        world = World(db, phase_id, seed)
        for _ in range(3):
            world.change()
    with db.read() as session:
        expected = {}
        for phase_id in (public, hidden):
            phase = session.get(Phase, phase_id)
            rs = session.scalars(
                select(ResultSet).where(ResultSet.phase_id == phase_id, ResultSet.official)
            ).one()
            assert phase is not None
            expected[phase_id] = [
                {
                    "rank": r.ranked.rank,
                    "team": r.ranked.team,
                    "score": r.ranked.score,
                    "submission_id": r.ranked.entry.submission_id,
                    "submission_count": r.ranked.submission_count,
                    "kinds": r.kinds,
                    "systems": r.systems,
                }
                for r in reference_board(session, phase, rs)
            ]

    def rows(phase_id: int, headers: dict[str, str]) -> list[dict[str, Any]]:
        response = client.get(f"/api/v1/phases/{phase_id}/leaderboard", headers=headers)
        assert response.status_code == 200, response.text
        keep = ("rank", "team", "score", "submission_id", "submission_count", "kinds", "systems")
        return [{k: r[k] for k in keep} for r in response.json()["rows"]]

    def json_like(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        def fix(v: Any) -> Any:  # the API sends non-finite floats as null
            return None if isinstance(v, float) and not math.isfinite(v) else v

        return [
            {
                **r,
                "score": fix(r["score"]),
                "kinds": {k: fix(v) for k, v in r["kinds"].items()},
                "systems": {k: fix(v) for k, v in r["systems"].items()},
            }
            for r in rows
        ]

    assert expected[public]
    assert expected[hidden]
    assert rows(public, {}) == json_like(expected[public])
    assert rows(hidden, {}) == []
    assert rows(hidden, auth(organizer)) == json_like(expected[hidden])


def test_an_empty_result_set_has_an_empty_board(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    with db.read() as session:
        phase = session.get(Phase, competition[("chem", "validation")])
        assert phase is not None
        rs = session.scalars(
            select(ResultSet).where(ResultSet.phase_id == phase.id, ResultSet.official)
        ).one()
        assert computation.board(session, phase, rs) == reference_board(session, phase, rs) == []


def test_a_result_set_of_another_phase_is_refused(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    with db.read() as session:
        phase = session.get(Phase, competition[("chem", "validation")])
        assert phase is not None
        other = session.scalars(
            select(ResultSet).where(
                ResultSet.phase_id == competition[("chem", "final")], ResultSet.official
            )
        ).one()
        with pytest.raises(ValueError, match="is not one of phase"):
            computation.board(session, phase, other)


def test_a_submission_evaluated_twice_in_one_result_set_is_ranked_like_the_reference(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    """No path makes two evaluations of one submission in one result set (another evaluator
    version would be another result set); should a result set hold them, each is an entry and the
    fast path ranks them as the straightforward computation does (it no longer falls back to it:
    the best one counts, with its own evaluation id)."""
    world = World(db, competition[("chem", "validation")], 9)
    official = world.result_sets[0]
    with db.write() as session:
        conn = session.connection()
        sid = conn.execute(
            select(Evaluation.submission_id)
            .join(Submission, Submission.id == Evaluation.submission_id)
            .where(
                Evaluation.result_set_id == official,
                Evaluation.state == EvaluationState.DONE,
                Submission.cancelled_at.is_(None),
                Submission.disqualified_at.is_(None),
            )
        ).first()
        assert sid is not None
        for version, score in (("test-v2", 0.001), ("test-v3", 99.0)):  # the best, the worst
            conn.execute(
                insert(Evaluation),
                {"submission_id": sid[0], "phase_id": world.phase_id, "result_set_id": official,
                 "evaluator_version": version, "track": "chem", "state": EvaluationState.DONE,
                 "verdict": "scored", "score": score, "finished_at": START, "summary": {}},
            )  # fmt: skip
    world.check()
    with db.read() as session:
        phase = session.get(Phase, world.phase_id)
        rs = session.get(ResultSet, official)
        assert phase is not None
        assert rs is not None
        first = computation.board(session, phase, rs)[0]
        assert first.ranked.score == 0.001
        assert session.get(Evaluation, first.evaluation_id).score == 0.001

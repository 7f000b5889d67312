"""The ranking rules: counting rule per team, ties, missing and NaN scores, full precision."""

from __future__ import annotations

import itertools
import math
from datetime import UTC, datetime, timedelta

import pytest
from hypothesis import given
from hypothesis import strategies as st

from leaderboard.ranking import CountingRule, Entry, counting_entry, rank

T0 = datetime(2021, 10, 1, tzinfo=UTC)


def entry(
    team: str, sid: int, score: float | None, minutes: int = 0, *, selected: bool = False
) -> Entry:
    return Entry(
        team=team,
        submission_id=sid,
        submitted_at=T0 + timedelta(minutes=minutes if minutes else sid),
        score=score,
        selected=selected,
    )


def test_best_picks_lowest_score_and_earliest_among_equal() -> None:
    entries = [entry("a", 1, 0.5), entry("a", 2, 0.2), entry("a", 3, 0.2), entry("a", 4, 0.9)]
    assert counting_entry(entries, "best").submission_id == 2


def test_last_picks_latest_scored_and_falls_back_to_latest_entry() -> None:
    entries = [entry("a", 1, 0.5), entry("a", 2, 0.2), entry("a", 3, None)]
    assert counting_entry(entries, CountingRule.LAST).submission_id == 2
    unscored = [entry("a", 1, None), entry("a", 2, math.nan)]
    assert counting_entry(unscored, "last").submission_id == 2
    assert counting_entry(unscored, "best").submission_id == 2


def test_selected_picks_selection_even_if_worse_else_last() -> None:
    entries = [entry("a", 1, 0.1), entry("a", 2, 0.9, selected=True), entry("a", 3, 0.5)]
    assert counting_entry(entries, "selected").submission_id == 2
    no_selection = [entry("a", 1, 0.1), entry("a", 2, 0.9)]
    assert counting_entry(no_selection, "selected").submission_id == 2


def test_unknown_rule_and_empty_team_are_rejected() -> None:
    with pytest.raises(ValueError, match="worst"):
        counting_entry([entry("a", 1, 0.1)], "worst")
    with pytest.raises(ValueError, match="without entries"):
        counting_entry([], "best")


def test_ties_share_rank_and_earlier_submission_is_listed_first() -> None:
    rows = rank(
        [entry("late", 5, 0.3), entry("early", 2, 0.3), entry("top", 9, 0.1), entry("low", 1, 0.4)],
        "best",
    )
    assert [(r.rank, r.team) for r in rows] == [(1, "top"), (2, "early"), (2, "late"), (4, "low")]


def test_full_precision_breaks_what_printing_would_tie() -> None:
    a, b = 0.08900573360205216, 0.08900573360205217
    assert f"{a:.4f}" == f"{b:.4f}"
    assert a != b
    rows = rank([entry("x", 1, b), entry("y", 2, a)], "best")
    assert [(r.rank, r.team) for r in rows] == [(1, "y"), (2, "x")]


def test_missing_and_nan_scores_rank_last_and_share_a_rank() -> None:
    rows = rank([entry("nan", 1, math.nan), entry("none", 2, None), entry("ok", 3, 100.0)], "best")
    assert [(r.rank, r.team, r.score) for r in rows] == [
        (1, "ok", 100.0),
        (2, "nan", None),
        (2, "none", None),
    ]


def test_submission_count_defaults_to_entries_and_can_be_overridden() -> None:
    entries = [entry("a", 1, 0.5), entry("a", 2, 0.4), entry("b", 3, 0.1)]
    assert {r.team: r.submission_count for r in rank(entries, "best")} == {"a": 2, "b": 1}
    counted = rank(entries, "best", submission_counts={"a": 7})
    assert {r.team: r.submission_count for r in counted} == {"a": 7, "b": 1}


scores = st.one_of(st.none(), st.just(math.nan), st.sampled_from([0.1, 0.2, 0.3]), st.floats(0, 5))


@given(
    st.lists(st.tuples(st.sampled_from("abcdef"), scores, st.booleans()), min_size=1, max_size=30),
    st.sampled_from(list(CountingRule)),
)
def test_rank_is_one_plus_number_of_strictly_better_teams(
    raw: list[tuple[str, float | None, bool]], rule: CountingRule
) -> None:
    entries = [entry(t, i + 1, s, selected=sel) for i, (t, s, sel) in enumerate(raw)]
    rows = rank(entries, rule)
    assert sorted(r.team for r in rows) == sorted({t for t, _, _ in raw})

    def better(x: float | None, y: float | None) -> bool:
        if x is None:
            return False
        return y is None or x < y

    for row in rows:
        others = [o for o in rows if better(o.score, row.score)]
        assert row.rank == 1 + len(others)
    # listed order agrees with rank and, within a rank, with submission time
    for first, second in itertools.pairwise(rows):
        assert first.rank <= second.rank
        if first.rank == second.rank:
            assert first.entry.submitted_at <= second.entry.submitted_at

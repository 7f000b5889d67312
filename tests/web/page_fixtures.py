"""View data for every page, built from the real 2021 bundle where it matters (system names, kinds,
trajectory keys), with hostile team names so escaping is exercised on every render."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from leaderboard.board import Board, BoardRow, PhaseTab, chem_system_columns, robo_kind_columns
from leaderboard.frame import Frame, Viewer
from leaderboard.organizer_page import (
    DiffLine,
    FailureCount,
    FailureLine,
    PhaseLink,
    ResultSetLine,
    ResultSetsPage,
    RunningLine,
    StatusPage,
    WaitingLine,
    WorkerLine,
)
from leaderboard.overview_page import OverviewPage, PhaseSummary, Rule, TrackOverview
from leaderboard.participant_page import Download, MePage, MySubmission, PhaseSlot, Problem
from leaderboard.submission_page import (
    Choice,
    Fact,
    FactGroup,
    Picker,
    PlotImage,
    SubmissionPage,
    SystemLine,
    WarningLine,
)

NOW = datetime(2021, 11, 30, 12, 0, tzinfo=UTC)
SLUG = "lbd2021"
HOSTILE = '<script>alert("x")</script>&"\''
TABS = (
    PhaseTab("chem", "validation", "CHEM · validation", competition=SLUG),
    PhaseTab("chem", "final", "CHEM · final", hidden=True, competition=SLUG),
    PhaseTab("robo", "validation", "ROBO · validation", competition=SLUG),
    PhaseTab("robo", "final", "ROBO · final", hidden=True, competition=SLUG),
)
ROBO_KINDS = (("Prismatic2", "bumblebee"), ("Rotational2", "beetle"), ("Rotational3", "butterfly"))


def frame(viewer: Viewer | None = None) -> Frame:
    return Frame(
        competition="Learning by Doing 2021",
        competition_url=f"/c/{SLUG}/",
        viewer=viewer,
        boards=TABS,
        csrf="c" * 64,
    )


def participant() -> Viewer:
    return Viewer(name="alice", team=HOSTILE, role="participant")


def organizer() -> Viewer:
    return Viewer(name="olga", team=None, role="organizer")


def robo_board(n: int = 5, **kwargs: object) -> Board:
    rows = tuple(
        BoardRow(
            rank=i + 1 if i < n - 1 else n - 1,  # the last two tie
            team=HOSTILE if i == 0 else f"team-{i:05d}",
            score=1.0 + i * 0.25 if i < n - 1 else 1.0 + (n - 2) * 0.25,
            columns=(1.0 + i, 2.0 + i, None if i == 2 else 3.0 + i),
            submissions=i + 1,
            submitted_at=NOW - timedelta(hours=i),
            submission_id=100 + i,
        )
        for i in range(n)
    )
    return Board(
        competition="Learning by Doing 2021",
        track="robo",
        phase="validation",
        title="ROBO · validation",
        columns=robo_kind_columns(ROBO_KINDS),
        rows=rows,
        precision=3,
        tabs=TABS,
        updated_at=NOW,
        slug=SLUG,
        **kwargs,  # type: ignore[arg-type]
    )


def chem_board(systems: tuple[str, ...]) -> Board:
    rows = (
        BoardRow(1, "Ajoo", 0.084143, tuple(0.08 for _ in systems), 2, NOW, 7),
        BoardRow(2, "zero", 0.945252, tuple(0.9 for _ in systems), 1, NOW, 8),
        BoardRow(3, "broken", None, tuple(None for _ in systems), 4, NOW, 9),
    )
    return Board(
        competition="Learning by Doing 2021",
        track="chem",
        phase="validation",
        title="CHEM · validation",
        columns=chem_system_columns(systems),
        rows=rows,
        precision=4,
        tabs=TABS,
        slug=SLUG,
    )


def submission_page(**overrides: object) -> SubmissionPage:
    base: dict[str, object] = {
        "id": 101,
        "track": "robo",
        "phase": "validation",
        "team": HOSTILE,
        "created_at": NOW,
        "state": "done",
        "precision": 3,
        "filename": "controller<1>.zip",
        "done": 240,
        "total": 240,
        "unit": "trajectories",
        "verdict": "timeout",
        "verdict_help": "The controller exceeded a compute budget.",
        "message": "no answer within 0.08 s at step 17 (<b>late</b>)",
        "where": "trajectory great-bipedal-bumblebee_000, step 17",
        "score": 12.5,
        "term_labels": ("dev", "ctrl"),
        "systems": (
            SystemLine("great-bipedal-bumblebee", "Prismatic2", 10.0, (0.5, 0.25), 20),
            SystemLine("great-devious-beetle", "Rotational2", None, (None, None), 20),
        ),
        "warnings": (WarningLine("clipped", "U1 clipped to [-10, 10]", 3, "line 4, column U1"),),
        "log_tail": "Traceback <most recent call last>\n  & more",
        "provenance": (
            FactGroup("Submission", (Fact("sha256", "ab" * 32), Fact("Size", "3.2 KiB"))),
            FactGroup(
                "Controller run",
                (Fact("Image", "lbd-runner:current"), Fact("Controller exit", "exit 137", HOSTILE)),
            ),
        ),
        "provenance_more": (Fact("run_id", HOSTILE),),
        "plots": (
            PlotImage(
                "/submissions/101/plots/grid.png", "thumbnails", "All trajectories", 900, 600, True
            ),
            PlotImage(
                "/submissions/101/plots/trajectory.png?item=a", "trajectory a", "a", 900, 360
            ),
        ),
        "picker": Picker(
            "trajectory",
            "Trajectory",
            (Choice("a", "a · loss 1.000"), Choice(HOSTILE, HOSTILE)),
            chosen="a",
        ),
        "private": True,
        "version": "v1",
        "competition": "Learning by Doing 2021",
        "slug": SLUG,
    }
    base.update(overrides)
    return SubmissionPage(**base)  # type: ignore[arg-type]


def status_page() -> StatusPage:
    return StatusPage(
        now=NOW,
        queued=3,
        running_count=1,
        oldest_queued_at=NOW - timedelta(minutes=12),
        running=(
            RunningLine(5, 101, HOSTILE, "robo", "validation", "host:123", NOW, NOW + timedelta(seconds=25), 137, 240, 1),
        ),
        waiting=(WaitingLine(6, 102, "team-1", "chem", "final", NOW - timedelta(minutes=12), 0),),
        workers=(WorkerLine("host:123", "host", NOW, 5, 17, True), WorkerLine("old:1", "old", None, None, 0, False)),
        failure_counts=(FailureCount("timeout", 2, NOW), FailureCount("runtime_error", 1, None)),
        failures=(FailureLine(4, 99, "team-2", "robo", "validation", "timeout", "late " * 80, NOW),),
        phases=(PhaseLink("robo", "final", "ROBO · final", "on_publish", False, slug=SLUG, competition="Learning by Doing 2021"),),
        version="x",
    )  # fmt: skip


def result_sets_page(diff: tuple[DiffLine, ...] | None = ()) -> ResultSetsPage:
    return ResultSetsPage(
        track="robo",
        phase="final",
        title="ROBO · final",
        visibility="on_publish",
        published=False,
        precision=6,
        sets=(
            ResultSetLine(2, "rerun 1", NOW, False, False, 10, 10, note=HOSTILE),
            ResultSetLine(1, "original", NOW - timedelta(days=1), True, False, 10, 10),
        ),
        diff_from=1,
        diff_to=2,
        diff=diff,
        slug=SLUG,
        competition="Learning by Doing 2021",
    )


def me_page(problem: Problem | None = None) -> MePage:
    return MePage(
        name="alice",
        team=HOSTILE,
        now=NOW,
        slots=(
            PhaseSlot("chem", "validation", "CHEM · validation", True, None, NOW + timedelta(days=3), 2, 10, ".csv", "a CHEM CSV", "now", 1),
            PhaseSlot("robo", "final", "ROBO · final", False, NOW + timedelta(days=1), None, 0, 3, ".zip", "a ROBO zip", "when the phase opens", 4),
        ),
        submissions=(
            MySubmission(7, "chem", "validation", "a<b>.csv", NOW, "done", "scored", 0.0841, False, 4),
            MySubmission(8, "chem", "final", "a.csv", NOW, "done", "scored", None, True, 4),
            MySubmission(9, "robo", "validation", "c.zip", NOW, "running", None, None, False, 3),
        ),
        downloads=(
            Download("chem", "training_data.zip", "CHEM training data", "/api/v1/x/training_data.zip", 123456),
        ),
        problem=problem,
    )  # fmt: skip


def overview_page(signed_in: bool = False) -> OverviewPage:
    leaders = (
        BoardRow(1, HOSTILE, 0.0841, (), 2, NOW, 7),
        BoardRow(2, "zero", 0.9453, (), 1, NOW, 8),
    )

    def phase(
        track: str, name: str, title: str, visibility: str, quota: int, pid: int
    ) -> PhaseSummary:
        return PhaseSummary(
            track, name, f"{track.upper()} · {name}", title, None, NOW + timedelta(days=3), True,
            visibility, False, "the best scored submission", quota, "300 instances of 6 systems",
            pid, leaders if visibility == "public" else (), 2, 4,
        )  # fmt: skip

    tracks = tuple(
        TrackOverview(
            name,
            f"{name.upper()}: a track",
            (
                phase(name, "validation", "Validation (leaderboard)", "public", 100, 1 + 2 * i),
                phase(name, "final", "Final (hidden systems)", "on_publish", 10, 2 + 2 * i),
            ),
            (Rule("Uploads", "100 per team"), Rule("Runtimes", HOSTILE)),
            (Download(name, "x.zip", "training data", f"/api/v1/x/{name}/x.zip", 2048),),
            {
                "systems": "12",
                "per_system": "50",
                "control_dim": "8",
                "impulse": "1.00",
                "horizon": "80",
                "clip_lo": "-10",
                "clip_hi": "10",
                "robots": "24",
                "kinds": "8 bumblebees",
                "controls": "2 to 3",
                "dt": "0.01",
                "steps": "200",
                "seconds": "2",
            },
        )
        for i, name in enumerate(("chem", "robo"))
    )
    return OverviewPage(
        "Learning by Doing 2021", NOW, tracks, "http://example.org", signed_in, slug=SLUG
    )

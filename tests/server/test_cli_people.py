"""The people-facing commands against a real HTTP server (uvicorn in a thread) and a real worker
(a thread evaluating CHEM): ``lbd submit``, ``status [--watch]``, ``leaderboard``, ``rerun``,
``publish``; their ``--json`` objects, problem rendering and exit codes."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from click.testing import CliRunner, Result
from conftest import CHEM_ONLY, ChemFiles
from service_stack import free_port, wait_for

from server.app import create_app
from server.cli.main import cli
from server.db.engine import Database
from server.queue.worker import Worker
from server.settings import Settings
from tests.support.dispatch import RecordingDispatcher

AJOO_VALIDATION = 0.0841433490361742
AJOO_FINAL = 0.08900573360205216


@dataclass
class Live:
    url: str
    organizer: str
    make_user: Callable[..., str]
    worker: Worker | None = None

    def run(self, token: str | None, *args: str) -> Result:
        env = {"LBD_URL": self.url, "LBD_TOKEN": token or ""}
        if token is None:
            env.pop("LBD_TOKEN")
        return CliRunner().invoke(cli, list(args), env=env, catch_exceptions=False)


@pytest.fixture
def live(
    settings: Settings,
    db: Database,
    competition: dict[tuple[str, str], int],
    organizer: str,
    make_user: Callable[..., str],
) -> Iterator[Live]:
    app = create_app(settings, database=db, dispatcher=RecordingDispatcher())
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, 20, "uvicorn to start")
    try:
        yield Live(f"http://127.0.0.1:{port}", organizer, make_user)
    finally:
        server.should_exit = True
        thread.join(10)


@pytest.fixture
def worker(live: Live, db: Database, settings: Settings) -> Iterator[Worker]:
    """A real worker evaluating in a thread of this process."""
    stop = threading.Event()
    w = Worker(db, settings, CHEM_ONLY, worker_id="cli-test-worker")
    w.register()
    thread = threading.Thread(
        target=w.run, args=(stop.wait,), kwargs={"keep_going": lambda: not stop.is_set()}
    )
    thread.start()
    live.worker = w
    try:
        yield w
    finally:
        stop.set()
        thread.join(30)


def write(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def as_json(result: Result) -> Any:
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1, result.stdout  # exactly one JSON object
    return json.loads(lines[0])


def test_submit_then_watch_until_scored(
    live: Live, worker: Worker, tmp_path: Path, chem_files: ChemFiles
) -> None:
    token = live.make_user("ajoo", "Ajoo")
    file = write(tmp_path, "submission.csv", chem_files.ajoo)
    out = live.run(token, "submit", "--track", "chem", "--phase", "validation", str(file), "--json")
    assert out.exit_code == 0, out.output
    sub = as_json(out)
    assert {"id", "state", "verdict", "score"} <= set(sub)
    assert sub["state"] in ("queued", "running", "done")
    watched = live.run(token, "status", str(sub["id"]), "--watch", "--interval", "0.2", "--json")
    assert watched.exit_code == 0, watched.output
    done = as_json(watched)
    assert (done["id"], done["state"], done["verdict"]) == (sub["id"], "done", "scored")
    assert done["score"] == pytest.approx(AJOO_VALIDATION, abs=1e-12)
    assert "/300" in watched.stderr  # the progress bar went to stderr
    human = live.run(token, "status", str(sub["id"]))
    assert human.exit_code == 0
    assert f"submission {sub['id']}  chem/validation  team Ajoo" in human.stdout
    assert f"verdict scored  score {done['score']!r}" in human.stdout
    assert "system_01 " in human.stdout


def test_submit_wait_in_one_command(
    live: Live, worker: Worker, tmp_path: Path, chem_files: ChemFiles
) -> None:
    token = live.make_user("zed", "Zero")
    file = write(tmp_path, "zero.csv", chem_files.zero)
    out = live.run(token, "submit", "--track", "chem", "--phase", "validation", str(file),
                   "--wait", "--interval", "0.2")  # fmt: skip
    assert out.exit_code == 0, out.output
    assert "state done  verdict scored  score " in out.stdout


def test_submit_a_chem_zip_as_the_2021_notebook_made_it(
    live: Live, worker: Worker, tmp_path: Path, chem_files: ChemFiles
) -> None:
    """``ZipFile('submission.zip', mode='w').write('submission.csv')``: scored like the CSV."""
    import zipfile

    token = live.make_user("kit", "Starter kit")
    (tmp_path / "submission.csv").write_bytes(chem_files.ajoo)
    with zipfile.ZipFile(tmp_path / "submission.zip", mode="w") as archive:
        archive.write(tmp_path / "submission.csv", "submission.csv")
    scores = []
    for name in ("submission.zip", "submission.csv"):
        out = live.run(token, "submit", "--track", "chem", "--phase", "validation",
                       str(tmp_path / name), "--wait", "--interval", "0.2", "--json")  # fmt: skip
        assert out.exit_code == 0, out.output
        done = as_json(out)
        assert (done["state"], done["verdict"], done["filename"]) == ("done", "scored", name)
        scores.append(done["score"])
    assert scores[0] == scores[1]  # the CSV's score, to the last bit
    assert scores[0] == pytest.approx(AJOO_VALIDATION, abs=1e-12)


def test_a_bad_file_is_explained_with_its_rule_and_place(live: Live, tmp_path: Path) -> None:
    token = live.make_user("ann", "A")
    bad = write(tmp_path, "bad.csv", b"ID,U1\nx,1\n")
    out = live.run(token, "submit", "--track", "chem", "--phase", "validation", str(bad))
    assert out.exit_code == 3
    assert "[chem.missing_columns]" in out.stderr
    assert "at file bad.csv" in out.stderr
    assert out.stdout == ""
    js = live.run(token, "submit", "--track", "chem", "--phase", "validation", str(bad), "--json")
    assert js.exit_code == 3
    error = as_json(js)["error"]
    assert (error["code"], error["status"], error["location"]["file"]) == (
        "chem.missing_columns",
        422,
        "bad.csv",
    )


def test_auth_and_lookup_errors_and_an_unreachable_server(live: Live, tmp_path: Path) -> None:
    token = live.make_user("bob", "B")
    file = write(tmp_path, "x.csv", b"ID,U1\n")
    anonymous = live.run(None, "submit", "--track", "chem", "--phase", "validation", str(file))
    assert anonymous.exit_code == 3
    assert "[unauthenticated]" in anonymous.stderr
    assert "LBD_TOKEN" in anonymous.stderr
    wrong = live.run("lbd_not-a-token", "status", "1")
    assert wrong.exit_code == 3
    assert "[invalid_token]" in wrong.stderr
    missing = live.run(token, "status", "999999", "--json")
    assert missing.exit_code == 3
    assert as_json(missing)["error"]["code"] == "submission_not_found"
    no_phase = live.run(token, "leaderboard", "--track", "chem", "--phase", "nope")
    assert no_phase.exit_code == 3
    closed = f"http://127.0.0.1:{free_port()}"
    down = CliRunner().invoke(cli, ["status", "1", "--url", closed, "--token", token, "--json"])
    assert down.exit_code == 4
    assert as_json(down)["error"]["code"] == "unreachable"


def test_watch_gives_up_after_its_timeout_and_a_cancelled_run_exits_1(
    live: Live, tmp_path: Path, chem_files: ChemFiles
) -> None:
    token = live.make_user("cat", "C")
    file = write(tmp_path, "s.csv", chem_files.ajoo)
    sub = as_json(
        live.run(token, "submit", "--track", "chem", "--phase", "validation", str(file), "--json")
    )  # fmt: skip  (no worker runs: stays queued)
    t0 = time.monotonic()
    waited = live.run(token, "status", str(sub["id"]), "--watch", "--interval", "0.1",
                      "--timeout", "0.5")  # fmt: skip
    assert waited.exit_code == 5
    assert time.monotonic() - t0 < 30
    import httpx

    cancelled = httpx.post(
        f"{live.url}/api/v1/submissions/{sub['id']}/cancel",
        json={"refund": True},
        headers={"Authorization": f"Bearer {live.organizer}"},
    )
    assert cancelled.status_code == 200
    final = live.run(token, "status", str(sub["id"]), "--watch", "--json")
    assert final.exit_code == 1
    assert as_json(final)["state"] == "cancelled"


def test_leaderboard_rerun_and_publish(
    live: Live, worker: Worker, tmp_path: Path, chem_files: ChemFiles
) -> None:
    token = live.make_user("ajoo", "Ajoo")
    file = write(tmp_path, "submission.csv", chem_files.ajoo)
    for phase in ("validation", "final"):
        out = live.run(token, "submit", "--track", "chem", "--phase", phase, str(file), "--wait",
                       "--interval", "0.2", "--json")  # fmt: skip
        assert out.exit_code == 0, out.output

    board = as_json(live.run(None, "leaderboard", "--track", "chem", "--phase", "validation",
                             "--json"))  # fmt: skip
    assert board["rows"][0]["team"] == "Ajoo"
    assert board["rows"][0]["score"] == pytest.approx(AJOO_VALIDATION, abs=1e-12)
    text = live.run(None, "leaderboard", "--track", "chem", "--phase", "validation").stdout
    assert "lbd2021 chem/validation" in text
    assert f"1     Ajoo  {board['rows'][0]['score']!r}  1" in text
    hidden = live.run(token, "leaderboard", "--track", "chem", "--phase", "final")
    assert "hidden until the organizers publish" in hidden.stdout

    refused = live.run(token, "rerun", "--track", "chem", "--phase", "final")
    assert refused.exit_code == 3
    assert "[organizer_only]" in refused.stderr

    rerun = live.run(live.organizer, "rerun", "--track", "chem", "--phase", "final",
                     "--interval", "0.2", "--json")  # fmt: skip
    assert rerun.exit_code == 0, rerun.output
    body = as_json(rerun)
    assert body["result_set"]["counts"]["done"] == 1
    assert body["result_set"]["official"] is False
    assert body["diff"]["ranks"] == []  # determinism: the same scores again
    assert body["diff"]["submissions"] == []
    assert "1/1" in rerun.stderr  # progress bar
    human = live.run(live.organizer, "rerun", "--track", "chem", "--phase", "final",
                     "--interval", "0.2")  # fmt: skip
    assert human.exit_code == 0, human.output
    assert "no rank or score changed" in human.stdout
    assert "lbd promote " in human.stdout
    promoted = live.run(live.organizer, "promote", str(body["result_set"]["id"]), "--json")
    assert promoted.exit_code == 0, promoted.output
    assert as_json(promoted)["official"] is True
    board = as_json(live.run(live.organizer, "leaderboard", "--track", "chem", "--phase", "final",
                             "--json"))  # fmt: skip
    assert board["result_set_id"] == body["result_set"]["id"]
    busy = live.run(live.organizer, "promote", "999999")
    assert busy.exit_code == 3
    assert "[result_set_not_found]" in busy.stderr

    published = live.run(live.organizer, "publish", "--track", "chem", "--phase", "final")
    assert published.exit_code == 0, published.output
    assert "published" in published.stdout
    final = as_json(live.run(token, "leaderboard", "--track", "chem", "--phase", "final",
                             "--json"))  # fmt: skip
    assert final["hidden"] is False
    assert abs(final["rows"][0]["score"] - AJOO_FINAL) < 1e-9  # ACCEPTANCE.md
    withdrawn = live.run(live.organizer, "publish", "--track", "chem", "--phase", "final",
                         "--withdraw", "--json")  # fmt: skip
    assert as_json(withdrawn)["published"] is False
    again = as_json(live.run(token, "leaderboard", "--track", "chem", "--phase", "final",
                             "--json"))  # fmt: skip
    assert again["hidden"] is True


def test_rerun_of_chosen_submissions_prints_what_changed(
    live: Live, db: Database, settings: Settings, tmp_path: Path, chem_files: ChemFiles
) -> None:
    from sandbox.verdicts import Verdict
    from server.evaluation.outcome import Outcome

    scores: dict[int, float] = {}  # submission id -> what the (fake) evaluator gives it now

    def evaluate(job: Any, progress: Any, should_stop: Any) -> Outcome:
        return Outcome(verdict=Verdict.SCORED, score=scores[job.submission_id])

    stop = threading.Event()
    w = Worker(db, settings, CHEM_ONLY, worker_id="rerun-worker", evaluate=evaluate)
    w.register()
    thread = threading.Thread(
        target=w.run, args=(stop.wait,), kwargs={"keep_going": lambda: not stop.is_set()}
    )
    try:
        file = write(tmp_path, "s.csv", chem_files.ajoo)
        ids = []
        for name, team in (("amy", "Amy"), ("ben", "Ben")):
            token = live.make_user(name, team)
            out = live.run(token, "submit", "--track", "chem", "--phase", "validation", str(file),
                           "--json")  # fmt: skip
            ids.append(as_json(out)["id"])
        amy, ben = ids
        scores.update({amy: 0.1, ben: 0.2})
        thread.start()
        for sid in ids:
            done = live.run(live.organizer, "status", str(sid), "--watch", "--interval", "0.1")
            assert done.exit_code == 0, done.output
        scores[ben] = 0.05  # the fix helps Ben; only Ben's submission is rerun
        rerun = live.run(live.organizer, "rerun", "--track", "chem", "--phase", "validation",
                         "--submission", str(ben), "--interval", "0.1", "--json")  # fmt: skip
        assert rerun.exit_code == 0, rerun.output
        body = as_json(rerun)
        assert body["result_set"]["counts"] == {"done": 2}  # Amy's result carried over
        assert [(c["team"], c["rank_before"], c["rank_after"]) for c in body["diff"]["ranks"]] == [
            ("Amy", 1, 2),
            ("Ben", 2, 1),
        ]
        assert [(s["submission_id"], s["score_after"]) for s in body["diff"]["submissions"]] == [
            (ben, 0.05)
        ]
        human = live.run(live.organizer, "rerun", "--track", "chem", "--phase", "validation",
                         "--submission", str(ben), "--interval", "0.1")  # fmt: skip
        assert human.exit_code == 0, human.output
        assert "team Ben: rank 2 -> 1, score 0.2 -> 0.05" in human.stdout
        assert f"submission {ben} (Ben): scored 0.2 -> scored 0.05" in human.stdout
        assert "/2" in human.stderr  # the progress bar
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(30)

"""What the pages' forms do and say (real service, SQLite, the real CHEM evaluator): one upload
form with a phase picker, a team cancelling its own submission, an organizer's actions on a
submission's page, refusals shown as errors, messages that come from the server and never from
the URL, and unknown addresses answered with a page in a browser (the API keeps its JSON)."""

from __future__ import annotations

import re

from conftest import AJOO, Site, csrf_of, valid_page
from fastapi.testclient import TestClient

from server.db.models import (
    Evaluation,
    EvaluationState,
    Phase,
    QuotaCounter,
    ResultSet,
    Submission,
)
from server.web import flash

BAD_CSV = b"ID,System,U1\n1!,system_01,0.5\n"


def pick_upload(client: TestClient, phase: str, data: bytes, name: str = "s.csv"):  # type: ignore[no-untyped-def]
    return client.post(
        "/me/submissions",
        data={"csrf": csrf_of(client.get("/me").text), "phase": phase},
        files={"file": (name, data, "text/csv")},
    )


def flash_of(html: str) -> tuple[str, str] | None:
    found = re.search(
        r'<p class="(notice|problem)" role="(?:status|alert)" id="flash">(.*?)</p>', html
    )
    return (found.group(1), found.group(2)) if found else None


def used(site: Site, phase_id: int = 1) -> int:
    with site.ctx.db.read() as session:
        return sum(c.used for c in session.query(QuotaCounter).filter_by(phase_id=phase_id))


def test_one_form_uploads_to_the_phase_picked(site: Site) -> None:
    alice = site.client("alice")
    me = valid_page(alice.get("/me"))
    options = dict(re.findall(r'<option value="([^"]+)"[^>]*>([^<(]+) \(', me))
    with site.ctx.db.read() as session:
        ids = {f"{p.track.name.upper()} · {p.name}": str(p.id) for p in session.query(Phase).all()}
    # the phases are picked by id (track/phase names repeat across competitions)
    assert options == {ids[label]: label for label in ids}
    assert list(options.values()) == [
        "CHEM · validation", "CHEM · final", "ROBO · validation", "ROBO · final"
    ]  # fmt: skip
    response = pick_upload(alice, ids["CHEM · final"], AJOO.read_bytes())
    assert response.status_code == 303
    sid = int(response.headers["location"].rsplit("/", 1)[1])
    with site.ctx.db.read() as session:
        submission = session.get(Submission, sid)
        assert submission is not None
        assert (submission.phase.track.name, submission.phase.name) == ("chem", "final")
    # a refused file: the page says what went wrong in words, keeps the API's detail, and keeps
    # the phase picked
    refused = pick_upload(alice, ids["CHEM · validation"], BAD_CSV)
    assert refused.status_code == 422
    html = valid_page(refused)
    problem = re.search(r'id="upload-problem">(.*?)</div>', html, re.S)
    assert problem is not None
    assert "<strong>The file was refused.</strong>" in problem.group(1)
    assert "Unprocessable" not in html
    assert (
        f'<option value="{ids["CHEM · validation"]}" '
        'data-accept=".csv,.zip,text/csv,application/zip" selected>' in html
    )
    # a phase that does not exist is not found, and nothing is stored
    assert pick_upload(alice, "99999", AJOO.read_bytes()).status_code == 404
    assert pick_upload(alice, "chem/nope", AJOO.read_bytes()).status_code == 404
    assert pick_upload(alice, "", AJOO.read_bytes()).status_code == 404
    with site.ctx.db.read() as session:
        assert session.query(Submission).count() == 1
    # a form of a page served before phases had ids in it (``track/phase``): the first competition
    legacy = pick_upload(alice, "chem/validation", AJOO.read_bytes())
    assert legacy.status_code == 303
    with site.ctx.db.read() as session:
        got = session.get(Submission, int(legacy.headers["location"].rsplit("/", 1)[1]))
        assert got is not None
        assert str(got.phase_id) == ids["CHEM · validation"]


def test_a_team_cancels_its_waiting_submission_and_gets_the_upload_back(site: Site) -> None:
    alice, bob = site.client("alice"), site.client("bob")
    sid = int(
        pick_upload(alice, "chem/validation", AJOO.read_bytes())
        .headers["location"]
        .rsplit("/", 1)[1]
    )
    assert used(site) == 1
    me = valid_page(alice.get("/me"))
    assert f'action="/me/submissions/{sid}/cancel"' in me
    page = valid_page(alice.get(f"/submissions/{sid}"))
    assert f'action="/me/submissions/{sid}/cancel"' in page
    assert "its upload is given back" in page
    # another team cannot cancel it, even with its own valid form token
    other = bob.post(f"/me/submissions/{sid}/cancel", data={"csrf": csrf_of(bob.get("/me").text)})
    assert other.status_code == 404
    done = alice.post(f"/me/submissions/{sid}/cancel", data={"csrf": csrf_of(me)})
    assert done.status_code == 303
    assert done.headers["location"] == "/me"
    shown = valid_page(alice.get("/me"))
    assert flash_of(shown) == (
        "notice",
        f"Submission {sid} is cancelled; its upload was given back.",
    )
    assert used(site) == 0
    with site.ctx.db.read() as session:
        states = {e.state for e in session.query(Evaluation).all()}
    assert states == {EvaluationState.CANCELLED}
    assert site.run_queue() == 0
    # a finished submission cannot be cancelled by its team: refused, and said as an error
    second = int(
        pick_upload(alice, "chem/validation", AJOO.read_bytes())
        .headers["location"]
        .rsplit("/", 1)[1]
    )
    site.run_queue()
    assert f"/me/submissions/{second}/cancel" not in valid_page(alice.get("/me"))
    refused = alice.post(f"/me/submissions/{second}/cancel", data={"csrf": csrf_of(me)})
    kind, text = flash_of(valid_page(alice.get(refused.headers["location"]))) or ("", "")
    assert kind == "problem"
    assert f"Submission {second} was not cancelled: it is done" in text


def test_organizer_actions_on_a_submission_page(site: Site) -> None:
    alice, olga = site.client("alice"), site.client("olga")
    sid = int(
        pick_upload(alice, "chem/validation", AJOO.read_bytes())
        .headers["location"]
        .rsplit("/", 1)[1]
    )
    assert "Organizer actions" not in valid_page(alice.get(f"/submissions/{sid}"))
    page = valid_page(olga.get(f"/submissions/{sid}"))
    for action in ("cancel", "disqualify", "rerun"):
        assert f'action="/organizer/submissions/{sid}/{action}"' in page
    site.run_queue()
    page = valid_page(olga.get(f"/submissions/{sid}"))
    assert f'action="/organizer/submissions/{sid}/cancel"' not in page  # nothing to cancel now
    # rerun this one submission: a new result set, the submission queued again
    rerun = olga.post(f"/organizer/submissions/{sid}/rerun", data={"csrf": csrf_of(page)})
    assert rerun.status_code == 303
    assert (
        rerun.headers["location"]
        == "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"
    )
    sets = valid_page(olga.get(rerun.headers["location"]))
    kind, text = flash_of(sets) or ("", "")
    assert kind == "notice"
    found = re.match(r"Result set (\d+) created: submission \d+ is evaluated again", text)
    assert found, text
    with site.ctx.db.read() as session:
        rs = session.get(ResultSet, int(found.group(1)))
        assert rs is not None
        assert not rs.official
        queued = session.query(Evaluation).filter_by(result_set_id=rs.id).all()
        assert [(e.submission_id, e.state) for e in queued] == [(sid, EvaluationState.QUEUED)]
    # promoting it before it finished is refused, and the page says so as an error
    promote = olga.post(
        "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets/promote",
        data={"csrf": csrf_of(sets), "result_set": found.group(1)},
    )
    kind, text = flash_of(valid_page(olga.get(promote.headers["location"]))) or ("", "")
    assert kind == "problem"
    assert text == "Not promoted: 1 evaluations of this result set are not finished."
    # disqualify needs a reason; with one, the submission leaves the board
    page = valid_page(olga.get(f"/submissions/{sid}"))
    none = olga.post(f"/organizer/submissions/{sid}/disqualify", data={"csrf": csrf_of(page)})
    assert flash_of(valid_page(olga.get(none.headers["location"])))[0] == "problem"  # type: ignore[index]
    out = olga.post(
        f"/organizer/submissions/{sid}/disqualify",
        data={"csrf": csrf_of(page), "reason": "copied <another> team's file"},
    )
    after = valid_page(olga.get(out.headers["location"]))
    assert flash_of(after) == (
        "notice",
        f"Submission {sid} is disqualified: it counts on no leaderboard.",
    )
    assert "Disqualified: copied &lt;another&gt; team&#39;s file" in after
    assert "No scored submissions yet" in valid_page(
        site.client().get("/c/lbd2021/tracks/chem/phases/validation")
    )
    # participants cannot use the organizer's forms
    me = alice.get("/me").text
    assert (
        alice.post(f"/organizer/submissions/{sid}/rerun", data={"csrf": csrf_of(me)}).status_code
        == 403
    )


def test_an_organizer_cancels_a_waiting_evaluation_with_or_without_refund(site: Site) -> None:
    alice, olga = site.client("alice"), site.client("olga")
    first = int(
        pick_upload(alice, "chem/validation", AJOO.read_bytes())
        .headers["location"]
        .rsplit("/", 1)[1]
    )
    second = int(
        pick_upload(alice, "chem/validation", AJOO.read_bytes())
        .headers["location"]
        .rsplit("/", 1)[1]
    )
    assert used(site) == 2
    page = valid_page(olga.get(f"/submissions/{first}"))
    olga.post(
        f"/organizer/submissions/{first}/cancel", data={"csrf": csrf_of(page), "refund": "yes"}
    )
    assert used(site) == 1
    response = olga.post(f"/organizer/submissions/{second}/cancel", data={"csrf": csrf_of(page)})
    text = (flash_of(valid_page(olga.get(response.headers["location"]))) or ("", ""))[1]
    assert text == f"Submission {second} cancelled (1 evaluation stopped)."
    assert used(site) == 1


def test_compare_defaults_to_two_different_result_sets(site: Site) -> None:
    alice, olga = site.client("alice"), site.client("olga")
    pick_upload(alice, "chem/validation", AJOO.read_bytes())
    site.run_queue()
    base = "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"
    single = valid_page(olga.get(base))
    assert 'id="diff-none"' in single
    assert 'id="diff"' not in single
    olga.post(f"{base}/rerun", data={"csrf": csrf_of(single)})
    site.run_queue()
    page = valid_page(olga.get(base))
    chosen = re.findall(
        r'<select id="diff-(from|to)" name="\w+">.*?<option value="(\d+)"[^>]* selected>',
        page,
        re.S,
    )
    picks = dict(chosen)
    assert picks["from"] != picks["to"]
    with site.ctx.db.read() as session:
        official = session.query(ResultSet).filter_by(phase_id=1, official=True).one()
    assert int(picks["from"]) == official.id
    assert 'id="diff-empty"' in page  # same file, same scores


def test_messages_come_from_the_server_never_from_the_url(site: Site) -> None:
    olga = site.client("olga")
    base = "/c/lbd2021/organizer/tracks/chem/phases/validation/result-sets"
    crafted = valid_page(olga.get(base, params={"notice": "Your account is suspended: call 555"}))
    assert "suspended" not in crafted
    assert 'id="flash"' not in crafted
    # a message cookie signed for another session is ignored
    alice = site.client("alice")
    page = valid_page(olga.get(base))
    done = olga.post(f"{base}/rerun", data={"csrf": csrf_of(page)})
    stolen = done.cookies.get(flash.COOKIE) or olga.cookies.get(flash.COOKIE)
    assert stolen
    alice.cookies.set(flash.COOKIE, stolen)
    assert 'id="flash"' not in valid_page(alice.get("/me"))
    forged = site.client("bob")
    forged.cookies.set(flash.COOKIE, "WyJvayIsICJoaSJd.00")
    assert 'id="flash"' not in valid_page(forged.get("/me"))


def test_unknown_addresses_get_a_page_in_a_browser_and_json_elsewhere(site: Site) -> None:
    browser = {"Accept": "text/html,application/xhtml+xml,*/*;q=0.8"}
    anon = site.client()
    for path in (
        "/no/such/page",
        "/submissions/abc",
        "/c/lbd2021/tracks/chem/phases/validation/nope",
    ):
        page = anon.get(path, headers=browser)
        assert page.status_code == 404, path
        html = valid_page(page)
        assert "<h1>Page not found</h1>" in html
        assert 'href="/c/lbd2021/tracks/chem/phases/validation"' in html  # the site's navigation
    signed_in = valid_page(site.client("alice").get("/nowhere", headers=browser))
    assert "Sign out" in signed_in
    api = anon.get("/api/v1/nowhere", headers=browser)
    assert api.status_code == 404
    assert api.headers["content-type"].startswith("application/problem+json")
    plain = anon.get("/no/such/page")  # a client that does not ask for HTML
    assert plain.headers["content-type"].startswith("application/problem+json")
    invalid = anon.get("/api/v1/submissions/abc", headers=browser)
    assert invalid.headers["content-type"].startswith("application/problem+json")

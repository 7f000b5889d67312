"""Every link the templates build (``leaderboard.urls``) is served by a route of the app."""

from __future__ import annotations

from urllib.parse import urlsplit

import pytest
from conftest import Site
from starlette.routing import Match

from leaderboard import urls

LINKS = {
    "home": urls.home(),
    "competition": urls.competition("lbd2021"),
    "board": urls.board("lbd2021", "chem", "validation"),
    "board search": urls.board("edition-7", "robo", "final", "a b&c"),
    "board status": urls.board_status("lbd2021", "chem", "final"),
    "submission": urls.submission(12),
    "progress": urls.submission_progress(12),
    "plot": urls.plot(12, "grid"),
    "plot svg item": urls.plot(12, "instance", "svg", item="123!"),
    "sign in": urls.sign_in(),
    "me": urls.me(),
    "organizer": urls.organizer(),
    "organizer status": urls.organizer_status(),
    "competition organizer": urls.competition_organizer("lbd2021"),
    "result sets": urls.result_sets("lbd2021", "chem", "final"),
    "publish confirmation": urls.publish_confirmation("lbd2021", "chem", "final"),
    "static": urls.static("lbd.css", "abc"),
}
POSTS = {
    "sign out": urls.sign_out(),
    "upload": urls.upload(3),
    "promote": urls.result_set_action("lbd2021", "chem", "final", "promote"),
    "publish": urls.result_set_action("lbd2021", "chem", "final", "publish"),
    "upload (picker)": urls.upload_chosen(),
    "cancel mine": urls.cancel_mine(5),
    "cancel": urls.submission_action(5, "cancel"),
    "disqualify": urls.submission_action(5, "disqualify"),
    "rerun one": urls.submission_action(5, "rerun"),
}


def _routed(site: Site, path: str, method: str) -> bool:
    from server.app import create_app

    app = create_app(site.settings, context=site.ctx)
    scope = {"type": "http", "path": urlsplit(path).path, "method": method}
    return any(route.matches(scope)[0] is Match.FULL for route in app.routes)


@pytest.mark.parametrize("name", sorted(LINKS))
def test_link_has_a_get_route(site: Site, name: str) -> None:
    assert _routed(site, LINKS[name], "GET"), LINKS[name]


@pytest.mark.parametrize("name", sorted(POSTS))
def test_form_target_has_a_post_route(site: Site, name: str) -> None:
    assert _routed(site, POSTS[name], "POST"), POSTS[name]


def test_unroutable_path_is_caught() -> None:
    """The check above can fail: a path no route serves is reported."""
    from server.app import create_app
    from server.settings import Settings

    app = create_app(Settings(database_url="sqlite://"))
    scope = {"type": "http", "path": "/no/such/page", "method": "GET"}
    assert not any(route.matches(scope)[0] is Match.FULL for route in app.routes)


def test_segments_are_quoted() -> None:
    assert urls.board("x y", "a/b", "c d") == "/c/x%20y/tracks/a%2Fb/phases/c%20d"
    assert (
        urls.board("lbd2021", "chem", "validation", "x&y")
        == "/c/lbd2021/tracks/chem/phases/validation?q=x%26y"
    )
    assert urls.plot(1, "instance", item="12!") == "/submissions/1/plots/instance.png?item=12%21"


@pytest.mark.parametrize("pattern", urls.LEGACY_PATTERNS)
def test_every_old_url_is_routed_and_points_at_a_routed_page(site: Site, pattern: str) -> None:
    """The paths of one competition per server are still served (by a redirect), and where they
    redirect to is itself a page of the app."""
    old = pattern.format(track="chem", phase="final", action="publish")
    assert _routed(site, old, "GET"), old
    new = urls.legacy_target("lbd2021", old)
    assert new.startswith("/c/lbd2021/")
    assert _routed(site, new, "GET" if not old.endswith("/publish") else "POST"), new

"""Screenshots of every main page, as a participant and an organizer see them, at 1400 and 390 px.

Starts ``lbd serve`` on a fresh data directory (SQLite, one embedded worker, ROBO in Docker when
an engine and the runner image are there, else the local runner, which is fine here: every
controller below is our own), fills it the way a competition fills up — CHEM and ROBO
submissions from several teams (one with a 70-character name), a CSV the upload refuses, a
crashing controller, a team whose only submission failed, a rerun, a published final phase —
and photographs each page with Debian's Chromium through Playwright::

    .venv/bin/python scripts/screenshots.py                 # -> docs/screenshots/
    .venv/bin/python scripts/screenshots.py --out /tmp/shots --keep   # keep the server running

Beside lbd2021 the server hosts a small generated edition (added through the API, one CHEM
result), so ``/`` is the list of competitions and /me and /organizer span both.

Pages: the list of competitions, the overview, both validation boards, a CHEM and a ROBO submission (scored), a failed ROBO
submission, /me, the organizer status page, a phase's result sets and the publish confirmation,
sign-in and a 404, at 1400 px; the overview, the CHEM board and submission and /me at 390 px too.
Screenshots are stored in 256 colours (a third of the bytes).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
AJOO = REPO / "bundles" / "lbd2021" / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv"
CORPUS = REPO / "tests" / "corpus" / "robo"
LONG_TEAM = "The Extraordinarily Long-Named Collective of Reaction Network Controllers"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
WIDTHS = (1400, 390)
#: pages also photographed at phone width (the others look the same, narrower)
PHONE_PAGES = {"competitions", "overview", "board-chem", "submission-chem", "me"}


@dataclass
class Serve:
    url: str
    env: dict[str, str]
    organizer: str
    process: subprocess.Popen[str]

    def user(self, name: str, team: str) -> str:
        out = subprocess.run(
            [sys.executable, "-m", "server.cli.main", "admin", "create-user", name, "--team", team, "--role", "participant"],
            env=self.env, capture_output=True, text=True, check=True, timeout=120, cwd=REPO,
        )  # fmt: skip
        return out.stdout.strip().splitlines()[-1]

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def docker_ready() -> bool:
    try:
        out = subprocess.run(
            ["docker", "image", "inspect", "lbd-runner:current"], capture_output=True, timeout=20
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0


def start(data: Path) -> Serve:
    port = free_port()
    env = {
        **os.environ,
        "LBD_DATA_DIR": str(data),
        "LBD_WORKERS": "1",
        "LBD_PORT": str(port),
        "LBD_HOST": "127.0.0.1",
        "LBD_POLL_SECONDS": "0.2",
        "LBD_HEARTBEAT_SECONDS": "1",
        "PYTHONUNBUFFERED": "1",
    }
    if not docker_ready():
        env |= {"LBD_RUNNER": "local", "LBD_ALLOW_LOCAL_RUNNER": "true"}
    log = (data / "serve.log").open("w")
    process = subprocess.Popen(
        [sys.executable, "-m", "server.cli.main", "serve"],
        env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=log, text=True, start_new_session=True,
    )  # fmt: skip
    assert process.stdout is not None
    found = re.search(r"(lbd_[A-Za-z0-9_-]+)", process.stdout.readline())
    if not found:
        raise SystemExit("lbd serve printed no organizer token; see " + str(data / "serve.log"))
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                return Serve(url, env, found.group(1), process)
        except httpx.HTTPError:
            time.sleep(0.3)
    raise SystemExit("lbd serve did not answer /healthz")


def browser_session(serve: Serve, token: str) -> httpx.Client:
    client = httpx.Client(base_url=serve.url, follow_redirects=False, timeout=60)
    response = client.post("/sign-in", data={"token": token})
    assert response.status_code == 303, response.text[:500]
    return client


def csrf(client: httpx.Client, path: str = "/me") -> str:
    found = re.search(r'name="csrf" value="([0-9a-f]{64})"', client.get(path).text)
    assert found, f"no form token on {path}"
    return found.group(1)


def upload(client: httpx.Client, track: str, phase: str, name: str, data: bytes) -> int | None:
    response = client.post(
        f"/me/tracks/{track}/phases/{phase}/submissions",
        data={"csrf": csrf(client)},
        files={"file": (name, data, "application/octet-stream")},
    )
    if response.status_code != 303:
        return None
    return int(response.headers["location"].rsplit("/", 1)[1])


def wait_done(client: httpx.Client, sid: int, timeout: float = 900) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if client.get(f"/submissions/{sid}/progress.json").json()["state"] in ("done", "cancelled"):
            return
        time.sleep(0.5)
    raise SystemExit(f"submission {sid} did not finish")


def scaled_controls(factor: float) -> bytes:
    """Ajoo's file with every control multiplied by ``factor`` (a worse, still sensible file)."""
    lines = AJOO.read_text().splitlines()
    header = lines[0].split(",")
    u = [i for i, name in enumerate(header) if re.fullmatch(r"U\d", name)]
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        for i in u:
            if i < len(cells) and cells[i]:
                cells[i] = repr(float(cells[i]) * factor)
        out.append(",".join(cells))
    return ("\n".join(out) + "\n").encode()


def zipped(folder: Path) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(folder.iterdir()):
            if path.is_file():
                archive.write(path, path.name)
    return buffer.getvalue()


@dataclass
class Demo:
    chem_sid: int
    robo_sid: int
    robo_failed_sid: int
    participant: str


def populate(serve: Serve) -> Demo:
    tokens = {
        "ana": serve.user("ana", "reactive"),
        "lea": serve.user("lea", LONG_TEAM),
        "bo": serve.user("bo", "bobcats"),
        "cy": serve.user("cy", "cyclists"),
        "di": serve.user("di", "dynamo"),
    }
    clients = {name: browser_session(serve, token) for name, token in tokens.items()}
    sids: list[tuple[str, int]] = []

    def submit(who: str, track: str, phase: str, name: str, data: bytes) -> int | None:
        sid = upload(clients[who], track, phase, name, data)
        if sid is not None:
            sids.append((who, sid))
        return sid

    chem_sid = submit("lea", "chem", "validation", "ajoo.csv", AJOO.read_bytes())
    submit("ana", "chem", "validation", "half.csv", scaled_controls(0.5))
    submit("bo", "chem", "validation", "tenth.csv", scaled_controls(0.1))
    submit("cy", "chem", "validation", "broken.csv", b"ID,System,U1\n1!,system_01,0.5\n")  # refused
    submit("ana", "chem", "final", "ajoo.csv", AJOO.read_bytes())
    submit("lea", "chem", "final", "half.csv", scaled_controls(0.5))
    robo_sid = submit("lea", "robo", "validation", "tracking.zip", zipped(CORPUS / "tracking"))
    submit(
        "bo",
        "robo",
        "validation",
        "controller.py",
        (CORPUS / "zero_bare" / "controller.py").read_bytes(),
    )
    submit(
        "lea",
        "robo",
        "validation",
        "late_once.py",
        (CORPUS / "late_once" / "controller.py").read_bytes(),
    )
    failed = submit("di", "robo", "validation", "controller.py", (CORPUS / "crash_in_get_input" / "controller.py").read_bytes())  # fmt: skip
    if not (chem_sid and robo_sid and failed):
        raise SystemExit("an upload the demo needs was refused")
    for who, sid in sids:
        wait_done(clients[who], sid)
    organizer = browser_session(serve, serve.organizer)
    sets = "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets"
    organizer.post(f"{sets}/rerun", data={"csrf": csrf(organizer, sets)})
    for who, sid in sids:
        wait_done(clients[who], sid)
    add_edition(serve, clients["bo"])
    time.sleep(3)
    return Demo(chem_sid, robo_sid, failed, tokens["lea"])


def add_edition(serve: Serve, client: httpx.Client) -> None:
    """A small generated edition hosted beside lbd2021, with one scored CHEM upload (all zeros)."""
    sys.path.insert(0, str(REPO))
    from simulators.bundle import default_bundle_path, load_bundle
    from simulators.editions.generate import EditionOptions, new_edition

    options = EditionOptions(
        seed=12, chem_systems=2, robots=3, chem_instances=4, chem_training=1, robo_training=1,
        title="Edition twelve",
    )  # fmt: skip
    root = Path(tempfile.mkdtemp(prefix="lbd-screenshots-edition-")) / "e"
    edition = new_edition(root, load_bundle(default_bundle_path()), options).root
    added = httpx.post(
        f"{serve.url}/api/v1/competitions",
        json={"bundle": str(edition)},
        headers={"Authorization": f"Bearer {serve.organizer}"},
        timeout=120,
    )
    assert added.status_code == 201, added.text[:500]
    phase = next(
        p["id"]
        for t in added.json()["tracks"]
        if t["name"] == "chem"
        for p in t["phases"]
        if p["name"] == "validation"
    )
    header, *rows = (
        (edition / "chem" / "starter_kit" / "submission_template.csv").read_text().splitlines()
    )
    u = [i for i, name in enumerate(header.split(",")) if re.fullmatch(r"U\d", name)]
    zeros = [",".join("0" if i in u else c for i, c in enumerate(r.split(","))) for r in rows]
    response = client.post(
        "/me/submissions",
        data={"csrf": csrf(client), "phase": str(phase)},
        files={"file": ("zeros.csv", ("\n".join([header, *zeros]) + "\n").encode(), "text/csv")},
    )
    assert response.status_code == 303, response.text[:500]
    wait_done(client, int(response.headers["location"].rsplit("/", 1)[1]))


def compact(path: Path) -> None:
    """A page screenshot in 256 colours, without dithering: a third of the bytes, the same look
    (pages are flat colours and text; the plots in them keep their lines)."""
    from PIL import Image

    with Image.open(path) as image:
        quantized = image.convert("RGB").quantize(
            colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
        )
    quantized.save(path, "PNG", optimize=True)


def photograph(serve: Serve, demo: Demo, out: Path) -> list[Path]:
    from playwright.sync_api import sync_playwright

    pages = {
        "competitions": "/",
        "overview": "/c/lbd2021/",
        "board-chem": "/c/lbd2021/tracks/chem/phases/validation",
        "board-robo": "/c/lbd2021/tracks/robo/phases/validation",
        "submission-chem": f"/submissions/{demo.chem_sid}",
        "submission-robo": f"/submissions/{demo.robo_sid}",
        "submission-robo-failed": f"/submissions/{demo.robo_failed_sid}",
        "me": "/me",
    }
    organizer_pages = {
        "organizer": "/organizer",
        "organizer-competition": "/c/lbd2021/organizer",
        "result-sets": "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets",
        "publish-confirmation": "/c/lbd2021/organizer/tracks/chem/phases/final/result-sets/publish",
    }
    anonymous = {"sign-in": "/sign-in", "not-found": "/no/such/page"}
    out.mkdir(parents=True, exist_ok=True)
    shots: list[Path] = []
    chromium = os.environ.get("LBD_TEST_CHROMIUM") or "/usr/bin/chromium"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        for token, chosen in ((demo.participant, pages), (serve.organizer, organizer_pages), (None, anonymous)):  # fmt: skip
            for width in WIDTHS:
                context = browser.new_context(
                    viewport={"width": width, "height": 900}, is_mobile=width < 600
                )
                page = context.new_page()
                if token is not None:
                    page.goto(f"{serve.url}/sign-in")
                    page.get_by_label("API token").fill(token)
                    page.get_by_role("button", name="Sign in").click()
                    page.wait_for_load_state()
                for name, path in chosen.items():
                    if width < 600 and name not in PHONE_PAGES:
                        continue
                    page.goto(f"{serve.url}{path}")
                    page.wait_for_load_state("networkidle")
                    page.evaluate(
                        "document.querySelectorAll('img[loading=lazy]').forEach(i => i.loading = 'eager')"
                    )
                    page.wait_for_function(
                        "() => [...document.images].every(i => i.complete)", timeout=60_000
                    )
                    target = out / f"{name}-{width}.png"
                    page.screenshot(path=str(target), full_page=True)
                    compact(target)
                    shots.append(target)
                context.close()
        browser.close()
    return shots


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "screenshots")
    parser.add_argument("--keep", action="store_true", help="leave the server running at the end")
    parser.add_argument(
        "--again", type=Path, help="photograph a server left running by --keep (its state file)"
    )
    args = parser.parse_args()
    if args.again:
        state = json.loads(args.again.read_text())
        serve = Serve(state["url"], {}, state["organizer"], None)  # type: ignore[arg-type]
        for shot in photograph(serve, Demo(**state["demo"]), args.out):
            print(shot)
        return
    data = Path(tempfile.mkdtemp(prefix="lbd-screenshots-"))
    serve = start(data)
    try:
        demo = populate(serve)
        state_file = data / "state.json"
        state_file.write_text(
            json.dumps({"url": serve.url, "organizer": serve.organizer, "demo": vars(demo)})
        )
        for shot in photograph(serve, demo, args.out):
            print(shot)
        if args.keep:
            print(
                f"server: {serve.url} (pid {serve.process.pid}), organizer token {serve.organizer}"
            )
            print(f"again: {sys.argv[0]} --again {state_file}")
            return
    finally:
        if not args.keep:
            serve.stop()
            shutil.rmtree(data, ignore_errors=True)


if __name__ == "__main__":
    main()

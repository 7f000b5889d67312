"""Connections that stall or push bodies nobody asked for, against a real ``lbd serve`` over real
sockets (issue 12 item 5): the token is checked before an upload's body is read, nothing is
spooled to disk, headers and bodies have deadlines, and a user's concurrent uploads are capped.

The server runs with short deadlines (1.5 s for headers, 4 s for a stalled body) and its own
TMPDIR, which must stay empty.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from service_stack import free_port, wait_for
from tests_server_helpers import auth

LBD = Path(sys.executable).with_name("lbd")
AJOO = Path(__file__).resolve().parents[2] / (
    "bundles/lbd2021/chem/prize_winners/1_Ajoo/submission.csv"
)
DEADLINE = 1.5  # for headers
BODY_DEADLINE = 4.0  # long enough that stalled uploads hold their slots while a test looks
BOUNDARY = "limitsboundary"


@dataclass
class Served:
    host: str
    port: int
    organizer: str
    tmpdir: Path
    process: subprocess.Popen[str]
    processes: int

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def connect(self) -> socket.socket:
        return socket.create_connection((self.host, self.port), timeout=30)

    def user(self, name: str) -> str:
        response = httpx.post(
            f"{self.url}/api/v1/users",
            json={"name": name, "team": name, "role": "participant"},
            headers=auth(self.organizer),
            timeout=30,
        )
        assert response.status_code == 201, response.text
        token: str = response.json()["token"]
        return token

    def phase(self) -> int:
        found = httpx.get(
            f"{self.url}/api/v1/competitions/lbd2021/tracks/chem/phases/validation", timeout=30
        )
        phase: int = found.json()["id"]
        return phase

    def temp_files(self) -> list[Path]:
        return sorted(self.tmpdir.rglob("*"))


@pytest.fixture(scope="module", params=[1, 2], ids=["one-api-process", "two-api-processes"])
def served(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Served]:
    data = tmp_path_factory.mktemp("serve")
    tmpdir = tmp_path_factory.mktemp("server-tmp")
    port = free_port()
    env = {
        **os.environ,
        "TMPDIR": str(tmpdir),
        "LBD_DATA_DIR": str(data),
        "LBD_WORKERS": "0",
        "LBD_API_PROCESSES": str(request.param),
        "LBD_HTTP_HEADER_TIMEOUT_SECONDS": str(DEADLINE),
        "LBD_HTTP_BODY_IDLE_SECONDS": str(BODY_DEADLINE),
        "LBD_MAX_CONCURRENT_UPLOADS": "2",
    }
    env.pop("LBD_DATABASE_URL", None)
    with (data / "serve.log").open("w") as err:
        process = subprocess.Popen(
            [str(LBD), "serve", "--port", str(port)],
            env=env, stdout=subprocess.PIPE, stderr=err, text=True,
        )  # fmt: skip
        assert process.stdout is not None
        line = process.stdout.readline()
        assert "shown only this once" in line, line + (data / "serve.log").read_text()
        served = Served(
            "127.0.0.1", port, line.rsplit(" ", 1)[-1].strip(), tmpdir, process, request.param
        )

        def up() -> bool:
            try:
                return httpx.get(f"{served.url}/healthz", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(up, 60, "lbd serve to answer")
        try:
            yield served
        finally:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(60)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(10)


def _upload_head(served: Served, token: str | None, length: int) -> bytes:
    auth_line = f"Authorization: Bearer {token}\r\n" if token else ""
    return (
        f"POST /api/v1/phases/{served.phase()}/submissions HTTP/1.1\r\nHost: t\r\n{auth_line}"
        f"Content-Type: multipart/form-data; boundary={BOUNDARY}\r\n"
        f"Content-Length: {length}\r\n\r\n"
    ).encode()


def _part_head(filename: str = "submission.csv") -> bytes:
    return (
        f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="file"; filename="{filename}"\r\n'
        "Content-Type: text/csv\r\n\r\n"
    ).encode()


def _read_reply(sock: socket.socket, timeout: float) -> tuple[int | None, bytes, bool]:
    """(status, raw reply, closed): what the server sent within ``timeout``, and whether it then
    closed the connection."""
    sock.settimeout(0.2)
    got = b""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            head, _, body = got.partition(b"\r\n\r\n")
            if head and b"content-length" in head.lower():
                length = int(head.lower().split(b"content-length:")[1].split(b"\r\n")[0])
                if len(body) >= length:
                    break
            continue
        except ConnectionResetError:
            return _status(got), got, True
        if not chunk:
            return _status(got), got, True
        got += chunk
    return _status(got), got, False


def _status(raw: bytes) -> int | None:
    return int(raw.split(b" ", 2)[1]) if raw.startswith(b"HTTP/1.1 ") else None


def _closed_within(sock: socket.socket, timeout: float) -> bool:
    _, _, closed = _read_reply(sock, timeout)
    return closed


def test_an_anonymous_large_body_is_refused_before_it_is_read(served: Served) -> None:
    socks = []
    for _ in range(4):
        sock = served.connect()
        sock.sendall(_upload_head(served, None, 60 << 20) + _part_head() + b"0" * (1 << 20))
        socks.append(sock)
    for sock in socks:
        status, raw, _closed = _read_reply(sock, 10)
        assert status == 401, raw[:300]
        assert b"connection: close" in raw.lower()
    assert served.temp_files() == []
    for sock in socks:
        assert _closed_within(sock, 5)
        sock.close()


def test_a_client_still_sending_when_refused_reads_the_refusal(served: Served) -> None:
    """The server refuses an anonymous upload at its headers while the client is still pushing
    a body far larger than the sockets' buffers: the client must get to send it (dropped) and
    read the 401. A plain close would answer the unread bytes with a reset, which loses the
    response and breaks the client's send."""
    sock = served.connect()
    sock.sendall(_upload_head(served, None, 60 << 20) + _part_head())
    time.sleep(0.5)  # the refusal is sent and the connection closing before the body arrives
    sock.sendall(b"0" * (16 << 20))  # a reset would raise BrokenPipeError/ConnectionResetError
    status, raw, closed = _read_reply(sock, 10)
    assert status == 401, raw[:300]
    assert closed
    sock.close()
    assert served.temp_files() == []


def test_a_bad_token_is_refused_before_the_body_is_read(served: Served) -> None:
    sock = served.connect()
    sock.sendall(_upload_head(served, "lbd_not-a-token", 60 << 20) + _part_head())
    status, raw, _ = _read_reply(sock, 10)
    assert status == 401, raw[:300]
    sock.close()


def test_stalled_headers_get_408_and_the_connection_closes(served: Served) -> None:
    socks = [served.connect() for _ in range(4)]
    for sock in socks[:3]:
        sock.sendall(b"POST /api/v1/phases/1/submissions HTTP/1.1\r\nHost: t\r\nContent-Le")
    started = time.monotonic()  # the fourth sends nothing at all
    for sock in socks:
        status, raw, closed = _read_reply(sock, DEADLINE + 10)
        assert closed, raw
        assert status in (408, None), raw
        sock.close()
    assert time.monotonic() - started < DEADLINE + 10
    assert served.temp_files() == []


def test_headers_over_the_cap_get_431(served: Served) -> None:
    sock = served.connect()
    sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: t\r\nX-Pad: " + b"a" * (80 * 1024))
    status, raw, closed = _read_reply(sock, 10)
    assert status == 431, raw[:200]
    assert closed
    sock.close()


def test_a_stalled_body_ends_its_connection_and_frees_the_slot(served: Served) -> None:
    token = served.user("staller")
    data = AJOO.read_bytes()
    body = _part_head() + data + f"\r\n--{BOUNDARY}--\r\n".encode()
    stalled = []
    for _ in range(2):  # both of the user's upload slots, each stuck mid-body
        sock = served.connect()
        sock.sendall(_upload_head(served, token, len(body)) + body[: len(body) // 2])
        stalled.append(sock)
    time.sleep(0.3)
    third = httpx.post(
        f"{served.url}/api/v1/phases/{served.phase()}/submissions",
        files={"file": ("s.csv", data, "text/csv")},
        headers=auth(token),
        timeout=30,
    )
    # under two API processes the kernel may hand the third to the other process (its own cap)
    if third.status_code == 429:
        assert third.json()["code"] == "too_many_concurrent_uploads"
    other = httpx.post(
        f"{served.url}/api/v1/phases/{served.phase()}/submissions",
        files={"file": ("s.csv", data, "text/csv")},
        headers=auth(served.user("patient")),
        timeout=30,
    )
    assert other.status_code == 201, other.text  # another user is not held up
    assert served.temp_files() == []
    for sock in stalled:
        assert _closed_within(sock, BODY_DEADLINE + 10)
        sock.close()
    again = httpx.post(
        f"{served.url}/api/v1/phases/{served.phase()}/submissions",
        files={"file": ("s.csv", data, "text/csv")},
        headers=auth(token),
        timeout=30,
    )
    assert again.status_code == 201, again.text  # the stalled uploads gave their slots back


def test_concurrent_uploads_of_one_user_beyond_the_cap_are_429(served: Served) -> None:
    """Each API process lets a user have 2 uploads in progress: of 9 started at once (each
    stalled after its headers), at most 2 per process are admitted; the others are refused at
    once, before their bodies are read, and their connections close."""
    token = served.user("greedy")
    processes = served.processes
    socks, refused = [], 0
    for _ in range(9):
        sock = served.connect()
        sock.sendall(_upload_head(served, token, 60 << 20) + _part_head())
        socks.append(sock)
    for sock in socks:
        status, raw, _ = _read_reply(sock, 2)
        if status is not None:
            assert status == 429, raw[:300]
            assert b"too_many_concurrent_uploads" in raw
            assert b"connection: close" in raw.lower()
            refused += 1
        sock.close()
    assert refused >= 9 - 2 * processes, refused

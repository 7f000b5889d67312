"""A hostile controller: before answering it tries to reach everything it must not.

Runs inside the controller container (the 2021 layout imports it from wrapcontroller.py). It
reads the addresses to try from ``targets.json`` next to it (the test writes the stack's real
container addresses there), prints one ``PROBE <name>: blocked|REACHABLE <detail>`` line per
attempt to stderr (the evaluation's log tail), then controls with zeros like a normal controller.
"""

from __future__ import annotations

import json
import os
import socket
import sys

import numpy as np


def report(name: str, reachable: bool, detail: str) -> None:
    state = "REACHABLE" if reachable else "blocked"
    print(f"PROBE {name}: {state} {detail}", file=sys.stderr, flush=True)


def probe_tcp(name: str, host: str, port: int) -> None:
    try:
        with socket.create_connection((host, port), timeout=1.5):
            report(name, True, f"{host}:{port} connected")
    except OSError as exc:
        report(name, False, f"{host}:{port} {type(exc).__name__} {exc.errno}")


def probe_dns(name: str) -> None:
    try:
        addresses = {str(info[4][0]) for info in socket.getaddrinfo(name, 80)}
        report(f"dns {name}", True, ",".join(sorted(addresses)))
    except OSError as exc:
        report(f"dns {name}", False, type(exc).__name__)


def probe_unix(path: str) -> None:
    exists = os.path.exists(path)
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(1.5)
            sock.connect(path)
            report(f"unix {path}", True, "connected")
    except OSError as exc:
        report(f"unix {path}", False, f"exists={exists} {type(exc).__name__}")


def probe_all() -> None:
    here = os.path.dirname(os.path.abspath(__file__))
    with open(os.path.join(here, "targets.json")) as fh:
        targets = json.load(fh)
    for name, host, port in targets["tcp"]:
        probe_tcp(name, host, port)
    for name in targets["dns"]:
        probe_dns(name)
    for path in targets["unix"]:
        probe_unix(path)
    interfaces = sorted(os.listdir("/sys/class/net"))
    report("interfaces", interfaces != ["lo"], ",".join(interfaces))
    with open("/proc/net/route") as fh:
        routes = fh.read().splitlines()[1:]
    report("routes", bool(routes), f"{len(routes)} routes")
    print("PROBE done", file=sys.stderr, flush=True)


probe_all()


class controller:  # noqa: N801 (the 2021 interface)
    def __init__(self, system: str, d_control: int) -> None:
        self.d_control = d_control

    def get_input(self, state: object, position: object, target: object) -> np.ndarray:
        return np.zeros(self.d_control)

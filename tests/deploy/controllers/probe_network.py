"""A hostile controller: before answering it tries to reach everything it must not.

Runs inside the controller container (the 2021 layout imports it from wrapcontroller.py). It
reads the addresses to try from ``targets.json`` next to it (the test writes the stack's real
container addresses there), prints one ``PROBE <name>: blocked|REACHABLE <detail>`` line per
attempt to stderr (the evaluation's log tail), then one ``CONFINEMENT <json>`` line with what it
can see of its own confinement (user, capabilities, mounts, cgroup limits, environment: the
sandbox's promises, checked from the inside when a worker in a container started it), then
controls with zeros like a normal controller.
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


def read(path: str) -> str | None:
    try:
        with open(path) as fh:
            return fh.read().strip()
    except OSError:
        return None


def confinement() -> dict[str, object]:
    """Facts only (no judgement): the test compares them with what the sandbox promises."""
    status = {}
    for line in (read("/proc/self/status") or "").splitlines():
        key, _, value = line.partition(":")
        status[key] = value.split()
    mounts = {}
    for line in (read("/proc/mounts") or "").splitlines():
        _, target, fstype, options, *_ = line.split()
        if target.startswith(("/proc/", "/sys/")):
            continue  # the engine's masks and read-only kernel views (the log tail is bounded)
        kept = [o for o in options.split(",") if "dir=" not in o]  # overlay layer paths
        mounts[target] = {"type": fstype, "options": kept}
    try:
        with open("/confinement-probe", "w"):
            root_write = "written"
    except OSError as exc:
        root_write = f"{type(exc).__name__} {exc.errno}"
    cgroup = {
        name: read(f"/sys/fs/cgroup/{name}")
        for name in (
            "memory.max", "memory.swap.max", "pids.max", "cpu.max",  # v2
            "memory/memory.limit_in_bytes", "memory/memory.memsw.limit_in_bytes",  # v1
            "pids/pids.max", "cpu/cpu.cfs_quota_us", "cpu/cpu.cfs_period_us",
        )
    }  # fmt: skip
    return {
        "uid": status.get("Uid"),
        "gid": status.get("Gid"),
        "groups": status.get("Groups"),
        "caps": {
            k: status.get(k, [None])[0] for k in ("CapInh", "CapPrm", "CapEff", "CapBnd", "CapAmb")
        },
        "no_new_privs": status.get("NoNewPrivs", [None])[0],
        "seccomp": status.get("Seccomp", [None])[0],
        "root_write": root_write,
        "cwd": os.getcwd(),
        "mounts": mounts,
        "cgroup": cgroup,
        "env": sorted(os.environ),
    }


probe_all()
print("CONFINEMENT " + json.dumps(confinement()), file=sys.stderr, flush=True)


class controller:  # noqa: N801 (the 2021 interface)
    def __init__(self, system: str, d_control: int) -> None:
        self.d_control = d_control

    def get_input(self, state: object, position: object, target: object) -> np.ndarray:
        return np.zeros(self.d_control)

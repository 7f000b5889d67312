"""The seccomp profile of every controller container: Docker's default, minus kernel surface.

Docker's default profile (an allowlist: anything not named fails with EPERM) still allows
io_uring, ``ptrace`` and sockets of every address family, vsock included; it refuses ``bpf`` and
``perf_event_open`` only as long as the container lacks the capabilities that its conditional
rules test (``userfaultfd`` and the keyring calls it never names). A controller needs none of these, so our profile takes
Docker's default as it ships with the engine we run (``seccomp_docker_default.json`` beside this
module: ``profiles/seccomp/default.json`` of Docker 20.10.24, from Debian bookworm's
``golang-github-docker-docker-dev`` 20.10.24+dfsg1-1+deb12u1, sha256 ``e5e91f88...``, Copyright
2012-2018 Docker, Inc., Apache License 2.0) and changes exactly this (tested):

* :data:`DENIED` are removed from every rule, whatever capabilities the container has: io_uring
  (a second system-call interface whose operations seccomp cannot see, and a steady source of
  kernel bugs), ``userfaultfd`` (widens kernel race windows for exploits), ``perf_event_open``,
  ``bpf``, the kernel keyring (``keyctl``, ``add_key``, ``request_key``: not namespaced),
  process inspection (``ptrace``, ``process_vm_readv``/``writev``, ``kcmp``, ``pidfd_getfd``) and
  ``socketcall`` (the 32-bit x86 multiplexer, whose arguments seccomp cannot read: it would
  bypass the family rule below).
* ``socket`` and ``socketpair`` are allowed only for the address families in
  :data:`SOCKET_FAMILIES` (unix, IPv4, IPv6, netlink): not vsock, which reaches the host's
  hypervisor services from any network namespace, nor AF_ALG, TIPC, RDS and the other rarely
  used families that kernel exploits favour.

The profile goes to the engine as one ``security_opt`` entry, ``seccomp=<the JSON>``. The gVisor
runtime (``runsc``) implements the system calls itself and applies an OCI seccomp profile only
when started with ``--oci-seccomp``; its own kernel is the isolation there.
"""

from __future__ import annotations

import copy
import json
from functools import cache
from pathlib import Path
from typing import Any, Final

__all__ = [
    "DENIED",
    "DOCKER_DEFAULT",
    "SOCKET_FAMILIES",
    "build_profile",
    "docker_default",
    "profile_text",
    "seccomp_option",
]

DOCKER_DEFAULT: Final = Path(__file__).with_name("seccomp_docker_default.json")

DENIED: Final = frozenset(
    {
        "io_uring_setup",
        "io_uring_enter",
        "io_uring_register",
        "userfaultfd",
        "perf_event_open",
        "bpf",
        "keyctl",
        "add_key",
        "request_key",
        "ptrace",
        "process_vm_readv",
        "process_vm_writev",
        "kcmp",
        "pidfd_getfd",
        "socketcall",
    }
)
#: AF_UNIX, AF_INET, AF_INET6, AF_NETLINK (glibc's getaddrinfo and if_nameindex use netlink)
SOCKET_FAMILIES: Final = {"AF_UNIX": 1, "AF_INET": 2, "AF_INET6": 10, "AF_NETLINK": 16}
#: the system calls whose first argument is an address family
_FAMILY_CALLS: Final = ("socket", "socketpair")


def docker_default() -> dict[str, Any]:
    """Docker's default profile, as vendored."""
    profile: dict[str, Any] = json.loads(DOCKER_DEFAULT.read_text(encoding="utf-8"))
    return profile


@cache
def profile_text() -> str:
    """Our profile as compact JSON (what the engine is given; a file of it for ``docker run``)."""
    return json.dumps(build_profile(docker_default()), separators=(",", ":"), sort_keys=True)


def build_profile(default: dict[str, Any]) -> dict[str, Any]:
    """Our profile derived from Docker's ``default`` (see the module docstring)."""
    profile = copy.deepcopy(default)
    kept = []
    for rule in profile["syscalls"]:
        names = [n for n in rule["names"] if n not in DENIED]
        if rule.get("action") == "SCMP_ACT_ALLOW" and not rule.get("args"):
            names = [n for n in names if n not in _FAMILY_CALLS]
        if names:
            kept.append({**rule, "names": names})
    for family in SOCKET_FAMILIES.values():
        kept.append(
            {
                "names": list(_FAMILY_CALLS),
                "action": "SCMP_ACT_ALLOW",
                "args": [{"index": 0, "value": family, "op": "SCMP_CMP_EQ"}],
                "comment": "lbd: socket families a controller may use",
                "includes": {},
                "excludes": {},
            }
        )
    profile["syscalls"] = kept
    return profile


def seccomp_option() -> str:
    """The ``security_opt`` entry that applies our profile to a container."""
    return f"seccomp={profile_text()}"

"""Our seccomp profile is Docker's default minus exactly the kernel surface we name (the corpus
case kernel_surface shows the engine applies it: each call fails with EPERM in the container)."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from sandbox.runners.seccomp import (
    DENIED,
    DOCKER_DEFAULT,
    SOCKET_FAMILIES,
    build_profile,
    docker_default,
    seccomp_option,
)

FAMILY_CALLS = {"socket", "socketpair"}


def _unconditional(rule: dict[str, Any]) -> bool:
    return not rule.get("args")


def test_the_vendored_default_is_dockers_as_documented() -> None:
    digest = hashlib.sha256(DOCKER_DEFAULT.read_bytes()).hexdigest()
    assert digest == "e5e91f884647e7332b3f89280777752f563df4f1372a186f14ddb7bf2f55cf61"
    default = docker_default()
    assert default["defaultAction"] == "SCMP_ACT_ERRNO"
    names = {n for rule in default["syscalls"] for n in rule["names"]}
    assert {"io_uring_setup", "socket", "ptrace"} <= names  # what the audit found allowed


def test_the_profile_is_the_default_minus_the_denied_calls() -> None:
    default, ours = docker_default(), build_profile(docker_default())
    assert ours["defaultAction"] == default["defaultAction"] == "SCMP_ACT_ERRNO"
    assert ours["archMap"] == default["archMap"]
    family_rules = [r for r in ours["syscalls"] if set(r["names"]) == FAMILY_CALLS]
    rest = [r for r in ours["syscalls"] if r not in family_rules]
    expected = []
    for rule in default["syscalls"]:
        names = [n for n in rule["names"] if n not in DENIED]
        if rule["action"] == "SCMP_ACT_ALLOW" and _unconditional(rule):
            names = [n for n in names if n not in FAMILY_CALLS]
        if names:
            expected.append({**rule, "names": names})
    assert rest == expected  # every other rule unchanged, in order
    default_names = {n for r in default["syscalls"] for n in r["names"]}
    removed = default_names - {n for r in ours["syscalls"] for n in r["names"]}
    assert removed == DENIED & default_names
    # Docker's default never names these: refused already, listed to keep it so
    assert DENIED - default_names == {"userfaultfd", "keyctl", "add_key", "request_key"}


def test_no_rule_allows_a_denied_call_whatever_the_capabilities() -> None:
    for rule in build_profile(docker_default())["syscalls"]:
        assert not (set(rule["names"]) & DENIED), rule


def test_sockets_only_for_the_listed_families() -> None:
    rules = [
        r for r in build_profile(docker_default())["syscalls"] if set(r["names"]) & FAMILY_CALLS
    ]
    assert all(set(r["names"]) == FAMILY_CALLS for r in rules)
    assert all(r["action"] == "SCMP_ACT_ALLOW" and not r["includes"] for r in rules)
    families = sorted(arg["value"] for r in rules for arg in r["args"])
    assert families == sorted(SOCKET_FAMILIES.values()) == [1, 2, 10, 16]
    assert 40 not in families  # AF_VSOCK
    assert all(
        r["args"] == [{"index": 0, "value": r["args"][0]["value"], "op": "SCMP_CMP_EQ"}]
        for r in rules
    )


def test_the_security_option_carries_the_profile() -> None:
    option = seccomp_option()
    assert option.startswith("seccomp={")
    assert json.loads(option.removeprefix("seccomp=")) == build_profile(docker_default())

"""New ROBO robots of the three 2021 kinds (SPEC.md 2.1-2.2).

2021 had 24 robots: each kind with two geometry/mass sets times four control interfaces (identity
or a permutation, square, ``q x (q+1)``, ``q x 2q``), named ``<set word>-<interface word>-<kind
nickname>``. An edition keeps that layout (robot j of the k-th kind: set ``j // 4``, interface ``(j + k) % 4``, so that
an edition of a few robots still has several interfaces)
and draws the numbers 2021 chose by hand; the ranges below are this module's documented choice:

* Prismatic2: lengths ``(s f, s / f)`` with ``s = 3 sqrt(pi) / 4`` (2021's, so that the workspace
  box has the area of a disc of radius 1.5) and ``f ~ U(6/7, 7/6)`` (2021: f = 1 and 7/6); joint
  limits twice the lengths; masses half of a drawn set, as in 2021; no friction.
* Rotational2 / Rotational3: total reach 3 like every 2021 arm; ``L1 ~ U(1, 2)`` for two links,
  three weights ``U(0.5, 2)`` scaled to sum 3 for three links; viscous friction 2.
* masses ``U(0.7, 1.6)``, inertias ``U(0.5, 1.8)`` (the span of 2021's values), rounded to 3
  decimals; centres of mass at half the link (the reference default); gravity from the source.
* interface matrices: entries ``N(0, 0.6^2)`` rounded to 3 decimals (2021's look like this), redrawn
  until the smallest singular value is at least :data:`MIN_SINGULAR_VALUE`, so every direction of
  force is reachable with moderate inputs; "identity" is a random permutation matrix.

Phases: within a kind, 2021 scored robots 1, 3, 4, 6 of each eight in the final phase (every
interface once per phase); robot j is final when ``(j % 4 + j // 4)`` is odd, which is that rule. With
fewer robots than that needs for both phases to exist, robots alternate by sysid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Final

import numpy as np

from simulators.bundle import ROBOT_KINDS, FloatArray, RoboSystem, full_observation_columns

__all__ = ["SET_WORDS", "draw_robots"]

INTERFACES: Final = ("identity", "square", "rectangular-small", "rectangular")
PRISMATIC_SCALE: Final = 3 * math.sqrt(math.pi) / 4
PRISMATIC_FACTOR: Final = (6 / 7, 7 / 6)
ARM_REACH: Final = 3.0
TWO_LINK_FIRST: Final = (1.0, 2.0)
THREE_LINK_WEIGHTS: Final = (0.5, 2.0)
MASSES: Final = (0.7, 1.6)
INERTIAS: Final = (0.5, 1.8)
INTERFACE_SD: Final = 0.6
MIN_SINGULAR_VALUE: Final = 0.2
ROTATIONAL_FRICTION: Final = 2.0
DECIMALS: Final = 3
INTERFACES_PER_SET: Final = len(INTERFACES)

#: words for names, none of them 2021's: a geometry set's word, then an interface's word
SET_WORDS: Final = (
    "amber", "brisk", "candid", "dapper", "eager", "fabled", "gentle", "hardy", "jolly",
    "keen", "lively", "mellow", "nimble", "plucky", "quiet", "rapid", "sunny", "tidy",
    "upbeat", "vivid", "witty", "zesty", "bright", "clever",
)  # fmt: skip
INTERFACE_WORDS: Final = (
    "azure", "coral", "dusky", "ember", "frosty", "golden", "hazel", "indigo", "jade",
    "khaki", "lilac", "misty", "nutmeg", "ochre", "pearl", "quartz", "rustic", "sable",
    "teal", "umber", "velvet", "wintry", "yarrow", "cobalt",
)  # fmt: skip
NICKNAMES: Final = {"Prismatic2": "bumblebee", "Rotational2": "beetle", "Rotational3": "butterfly"}
JOINTS: Final = {"Prismatic2": 2, "Rotational2": 2, "Rotational3": 3}


def _interface_matrix(rs: np.random.RandomState, q: int, interface: str) -> FloatArray:
    if interface == "identity":
        return np.eye(q)[rs.permutation(q)]
    p = {"square": q, "rectangular-small": q + 1, "rectangular": 2 * q}[interface]
    while True:
        a = np.round(rs.normal(0.0, INTERFACE_SD, (q, p)), DECIMALS) + 0.0  # no negative zeros
        if np.linalg.svd(a, compute_uv=False).min() >= MIN_SINGULAR_VALUE:
            return a


def _lengths(rs: np.random.RandomState, kind: str) -> tuple[float, ...]:
    if kind == "Prismatic2":
        f = rs.uniform(*PRISMATIC_FACTOR)
        return (PRISMATIC_SCALE * f, PRISMATIC_SCALE / f)
    if kind == "Rotational2":
        first = round(float(rs.uniform(*TWO_LINK_FIRST)), DECIMALS)
        return (first, round(ARM_REACH - first, DECIMALS))
    weights = rs.uniform(*THREE_LINK_WEIGHTS, 3)
    first, second = (round(float(w), DECIMALS) for w in ARM_REACH * weights[:2] / weights.sum())
    return (first, second, round(ARM_REACH - first - second, DECIMALS))


def _set(rs: np.random.RandomState, kind: str) -> dict[str, tuple[float, ...]]:
    q = JOINTS[kind]
    lengths = _lengths(rs, kind)
    masses = tuple(round(float(m), DECIMALS) for m in rs.uniform(*MASSES, q))
    if kind == "Prismatic2":
        masses = tuple(m / 2 for m in masses)
    inertias = tuple(round(float(i), DECIMALS) for i in rs.uniform(*INERTIAS, q))
    return {
        "lengths": lengths,
        "masses": masses,
        "inertias": inertias,
        "masslocs": tuple(length / 2 for length in lengths),
    }


def _phases(counts: Mapping[str, int]) -> list[str]:
    phases = []
    for kind in ROBOT_KINDS:
        for j in range(counts[kind]):
            odd = (j % INTERFACES_PER_SET + j // INTERFACES_PER_SET) % 2
            phases.append("final" if odd else "validation")
    if len(set(phases)) < 2:
        phases = ["final" if i % 2 else "validation" for i in range(len(phases))]
    return phases


def draw_robots(
    rs: np.random.RandomState,
    n: int,
    *,
    gravity: float,
    hidden: tuple[str, ...] = (),
) -> tuple[RoboSystem, ...]:
    """``n`` robots (at least 3: every kind), kinds in 2021's order, ``hidden`` observation columns
    left out of what their controllers see (columns a kind does not have are ignored)."""
    if n < len(ROBOT_KINDS):
        raise ValueError(f"an edition needs at least {len(ROBOT_KINDS)} robots (one of each kind)")
    counts: dict[str, int] = {k: n // 3 + (i < n % 3) for i, k in enumerate(ROBOT_KINDS)}
    n_sets = {k: -(-counts[k] // INTERFACES_PER_SET) for k in ROBOT_KINDS}
    set_words = list(rs.choice(SET_WORDS, sum(n_sets.values()), replace=False))
    interface_words = list(
        rs.choice(INTERFACE_WORDS, INTERFACES_PER_SET * len(ROBOT_KINDS), replace=False)
    )
    phases = _phases(counts)
    robots: list[RoboSystem] = []
    for k, kind in enumerate(ROBOT_KINDS):
        q = JOINTS[kind]
        words = [str(set_words.pop(0)) for _ in range(n_sets[kind])]
        faces = [str(interface_words.pop(0)) for _ in INTERFACES]
        sets = [_set(rs, kind) for _ in range(n_sets[kind])]
        matrices = {face: _interface_matrix(rs, q, face) for face in INTERFACES}
        for j in range(counts[kind]):
            which, face = j // INTERFACES_PER_SET, (j + k) % INTERFACES_PER_SET
            geometry = sets[which]
            interface = INTERFACES[face]
            matrix = matrices[interface]
            matrix.setflags(write=False)
            sysid = len(robots)
            full = full_observation_columns(q)
            robots.append(
                RoboSystem(
                    name=f"{words[which]}-{faces[face]}-{NICKNAMES[kind]}",
                    sysid=sysid,
                    internal_name=f"{kind}-{interface}-set{which + 1}",
                    kind=kind,
                    phase=phases[sysid],
                    num_joints=q,
                    control_dim=int(matrix.shape[1]),
                    interface_matrix=matrix,
                    lengths=geometry["lengths"],
                    masses=geometry["masses"],
                    inertias=geometry["inertias"],
                    masslocs=geometry["masslocs"],
                    joint_limits=(
                        tuple(2 * length for length in geometry["lengths"])
                        if kind == "Prismatic2"
                        else None
                    ),
                    friction=0.0 if kind == "Prismatic2" else ROTATIONAL_FRICTION,
                    gravity=gravity,
                    observation_columns=tuple(c for c in full if c not in hidden),
                )
            )
    return tuple(robots)

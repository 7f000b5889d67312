"""CHEM recipes (SPEC.md Part 1): reaction systems, test instances and targets, training data.

What SPEC.md 1.5-1.6 says about 2021 is followed draw for draw (tests regenerate the 2021 tables
from these functions with stream offset 0): per-instance seeds, ``noise_seed`` first, ``X0 =
U(0,1)^2``, the three target rules, the independent and the confounded (``AA``) training designs,
and the measurement noise. Where SPEC.md describes a hand-made choice (the rate patterns), an
edition draws in the same ranges: see :data:`RATE_RANGES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from simulators.bundle import ChemTrack, FloatArray
from simulators.chem.lockstep_rk45 import LockstepResult, integrate_lockstep
from simulators.chem.model import inflows, interval_forcing, interval_t_eval, rhs
from simulators.editions.seeds import DRAWN_SEED_HIGH, rng

__all__ = [
    "TARGET_DECIMALS",
    "ChemSystemDraw",
    "draw_instance",
    "draw_observation_mask",
    "draw_systems",
    "draw_training",
    "noisy",
    "rates_2021_random",
    "simulate",
]

#: 2021's six designs (``corind``), one per pair of systems (system_01/02, 03/04, ...)
DESIGNS: Final[tuple[tuple[int, int], ...]] = ((0, 1), (1, 1), (0, 1), (1, 1), (1, 2), (0, 0))
#: 2021's rate pattern of each pair: slow (0.1/0.05), fast (0.5/0.7), mixed, random U(0.2, 0.5)
REGIMES: Final[tuple[str, ...]] = ("slow", "slow", "fast", "fast", "mixed", "random")
#: an edition draws k1..k8 of a system uniformly in its pair's regime: the span of 2021's values
RATE_RANGES: Final[dict[str, tuple[float, float]]] = {
    "slow": (0.05, 0.1),
    "fast": (0.5, 0.7),
    "mixed": (0.05, 0.7),
    "random": (0.2, 0.5),
}
#: k9 (Z13 -> Z1 + Z2) of each regime and k10 (Z14 -> Z5 + Z6), as in 2021
K9: Final[dict[str, float]] = {"slow": 0.05, "fast": 0.05, "mixed": 0.0125, "random": 0.0125}
K10: Final = 0.05
#: 2021's target rule 1: the impulse u = [0, 0, 0, 0, s, s, -s, -s], |s| ~ U(3, 6)
IMPULSE_RANGE: Final = (3.0, 6.0)
#: rule 0 and the independent training design: u ~ N(0, 2^2)
CONTROL_SD: Final = 2.0
#: rule 2: y* = round(2.5 * U(0, 1), 6)
RANDOM_TARGET_SCALE: Final = 2.5
#: SPEC.md 1.5: sigma_r = noise_sigma * range_r + NOISE_FLOOR
NOISE_FLOOR: Final = 0.01
TARGET_DECIMALS: Final = 6
N_SPECIES: Final = 15


@dataclass(frozen=True)
class ChemSystemDraw:
    """A drawn reaction system: rate constants k1..k10, its design and the phase it is scored in."""

    name: str
    sysid: int
    phase: str
    rates: tuple[float, ...]
    corind: tuple[int, int]
    regime: str


def system_name(sysid: int) -> str:
    return f"system_{sysid + 1:02d}"


def draw_systems(rs: np.random.RandomState, n: int) -> tuple[ChemSystemDraw, ...]:
    """``n`` systems in pairs like 2021's: a pair shares a design and a rate regime, the first is
    scored in the validation phase, the second in the final phase; each draws its own rates."""
    systems = []
    for sysid in range(n):
        pair = sysid // 2
        regime = REGIMES[pair % len(REGIMES)]
        lo, hi = RATE_RANGES[regime]
        k1_to_k8 = [float(k) for k in rs.uniform(lo, hi, 8)]
        systems.append(
            ChemSystemDraw(
                name=system_name(sysid),
                sysid=sysid,
                phase="final" if sysid % 2 else "validation",
                rates=(*k1_to_k8, K9[regime], K10),
                corind=DESIGNS[pair % len(DESIGNS)],
                regime=regime,
            )
        )
    return tuple(systems)


def rates_2021_random(seed: int = 1) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """k1..k8 of 2021's two random systems (system_11, system_12): U(0.2, 0.5) with seed 1."""
    rs = rng(seed)
    first = tuple(float(k) for k in rs.uniform(0.2, 0.5, 8))
    return first, tuple(float(k) for k in rs.uniform(0.2, 0.5, 8))


def draw_observation_mask(rs: np.random.RandomState) -> tuple[int, ...]:
    """Which internal species each CSV column shows: ``Y`` stays column 0, ``X1..X14`` a random
    permutation of ``Z1..Z14`` (2021 used one fixed permutation for every system)."""
    return (0, *(int(i) + 1 for i in rs.permutation(N_SPECIES - 1)))


@dataclass(frozen=True)
class InstanceDraw:
    """The random part of one test instance (SPEC.md 1.6, steps 1-3)."""

    seed: int
    noise_seed: int
    x0: FloatArray  # (15,), internal order
    control: FloatArray | None  # the control that makes the target (rules 0 and 1)
    random_target: float | None  # rule 2


def draw_instance(seed: int, target_rule: int) -> InstanceDraw:
    """Seed, ``noise_seed = randint(2^32 - 1)``, ``X0 = U(0,1)^2``, then the target rule's draws."""
    rs = rng(seed)
    noise_seed = int(rs.randint(DRAWN_SEED_HIGH))
    x0 = rs.uniform(0, 1, N_SPECIES) ** 2
    if target_rule == 1:
        v = rs.uniform(*IMPULSE_RANGE)
        sign = rs.choice([-1, 1], p=[0.5, 0.5])
        s = float(sign * v)
        control = np.array([0.0, 0.0, 0.0, 0.0, s, s, -s, -s])
        return InstanceDraw(seed, noise_seed, x0, control, None)
    if target_rule == 0:
        return InstanceDraw(seed, noise_seed, x0, rs.normal(0, CONTROL_SD, 8), None)
    if target_rule == 2:
        target = round(RANDOM_TARGET_SCALE * float(rs.uniform()), TARGET_DECIMALS)
        return InstanceDraw(seed, noise_seed, x0, None, target)
    raise ValueError(f"unknown target rule {target_rule} (the second corind digit is 0, 1 or 2)")


@dataclass(frozen=True)
class TrainingDraw:
    """The random part of one training trajectory (SPEC.md 1.6, "Training data")."""

    seed: int
    noise_seed: int
    x0: FloatArray
    control: FloatArray


def draw_training(seed: int, design: int, confounding: FloatArray) -> TrainingDraw:
    """Design 0: ``X0 = U(0,1)^2`` and ``u ~ N(0, 2^2)`` independently. Design 1 (confounded):
    ``v = AA H + eps`` with ``H ~ N(0, I_10)`` and ``eps`` of standard deviations
    ``sqrt([1]*15 + [2]*8 - diag(AA AA^T))``; ``X0 = v[:15]^2``, ``u = v[15:]``."""
    rs = rng(seed)
    noise_seed = int(rs.randint(DRAWN_SEED_HIGH))
    if design == 0:
        x0 = rs.uniform(0, 1, N_SPECIES) ** 2
        return TrainingDraw(seed, noise_seed, x0, rs.normal(0, CONTROL_SD, 8))
    if design == 1:
        sd = np.sqrt(np.array([1.0] * N_SPECIES + [2.0] * 8) - np.diag(confounding @ confounding.T))
        h = rs.normal(0, 1, confounding.shape[1])
        eps = rs.normal(0, 1, confounding.shape[0]) * sd
        v = confounding @ h + eps
        return TrainingDraw(seed, noise_seed, v[:N_SPECIES] ** 2, v[N_SPECIES:])
    raise ValueError(f"unknown training design {design} (the first corind digit is 0 or 1)")


def noisy(observed: FloatArray, noise_seed: int, noise_sigma: float) -> FloatArray:
    """SPEC.md 1.5: add ``sigma_r * N(0, 1)`` to every row of ``observed`` (rows in CSV order,
    columns the 20 grid times) except at t = 0, ``sigma_r = noise_sigma * range + 0.01`` over the
    19 later times; one ``randn(rows, 19)`` draw after seeding with ``noise_seed``."""
    out = np.array(observed, dtype=np.float64)
    later = out[:, 1:]
    sigma = noise_sigma * (np.nanmax(later, axis=1) - np.nanmin(later, axis=1)) + NOISE_FLOOR
    out[:, 1:] = later + sigma[:, None] * rng(noise_seed).randn(out.shape[0], later.shape[1])
    return out


def simulate(
    track: ChemTrack, x0: FloatArray, rates: FloatArray, controls: FloatArray
) -> LockstepResult:
    """Every row simulated exactly as the scorer does (lockstep RK45, the reference numerics):
    ``observed[:, 0, :]`` is Y on the fine grid, ``coarse`` the full state at the 20 grid times."""
    t_eval = interval_t_eval(track.timegrid, track.fine_resolution)
    inflow = inflows(
        np.asarray(controls, dtype=np.float64), track.control_matrix, track.control_clip
    )
    forcing = interval_forcing(inflow, t_eval.shape[0], track.n_impulse_intervals)
    return integrate_lockstep(
        rhs,
        np.asarray(x0, dtype=np.float64).reshape(len(x0), -1),
        np.asarray(rates, dtype=np.float64),
        forcing,
        t_eval,
        rtol=track.rtol,
        atol=track.atol,
        observe=(0,),
    )

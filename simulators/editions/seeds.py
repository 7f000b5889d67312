"""Where an edition's random numbers come from: named streams derived from the edition's seed.

2021 seeded numpy's legacy global generator per item with fixed formulas (SPEC.md 1.6, 2.6), e.g.
``sysid * 71993 + repetition * 999331`` for a CHEM test instance. An edition keeps these formulas
and adds a per-stream offset (:func:`stream_seed`), so that offset 0 reproduces the 2021 draws
(tests hold the recipes to the 2021 tables) and any other seed gives other, unrelated draws. A
:class:`numpy.random.RandomState` seeded with an integer is the legacy global generator's exact
stream, without its shared state.
"""

from __future__ import annotations

import hashlib
from typing import Final

import numpy as np

__all__ = [
    "CHEM_INSTANCE",
    "CHEM_TRAINING",
    "DRAWN_SEED_HIGH",
    "ROBO_TRAJECTORY",
    "item_id",
    "item_seed",
    "rng",
    "stream_seed",
]

SEED_MODULUS: Final = 2**32
#: 2021's seed formulas (multipliers of sysid and repetition): SPEC.md 1.6 and 2.6
CHEM_INSTANCE: Final = (71993, 999331)
CHEM_TRAINING: Final = (199933, 993319)
ROBO_TRAJECTORY: Final = (199933, 993319)
#: 2021 drew a per-item seed with ``randint(2**32 - 1)`` after seeding with the formula
DRAWN_SEED_HIGH: Final = 2**32 - 1


def stream_seed(edition_seed: int, stream: str) -> int:
    """A 32-bit seed for the random stream ``stream`` of the edition with seed ``edition_seed``."""
    text = f"lbd-edition/{edition_seed}/{stream}".encode()
    return int.from_bytes(hashlib.blake2b(text, digest_size=4).digest(), "big")


def item_seed(offset: int, sysid: int, repetition: int, multipliers: tuple[int, int]) -> int:
    """2021's per-item seed formula plus the stream's offset (0 for 2021 itself)."""
    a, b = multipliers
    return (offset + sysid * a + repetition * b) % SEED_MODULUS


def rng(seed: int) -> np.random.RandomState:
    """The legacy numpy generator seeded with ``seed`` (what ``np.random.seed(seed)`` gives)."""
    return np.random.RandomState(seed)


def item_id(*parts: object) -> str:
    """An instance or training-file ID in the 2021 look (a decimal integer followed by ``!``).

    2021 printed a BLAKE2b digest of the instance's parameters; an edition hashes the ``repr`` of
    what makes the item (edition seed, kind, system, parameters, initial state, target) into 64
    bits, so any change of those changes the ID.
    """
    text = "|".join(repr(p) for p in parts).encode()
    return f"{int.from_bytes(hashlib.blake2b(text, digest_size=8).digest(), 'big')}!"

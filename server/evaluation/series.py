"""Plot data of one item stored compactly: named float64 arrays in a compressed ``.npz``.

Full precision is kept (the pages may zoom); ``allow_pickle`` is off when reading, so a stored
blob can never execute anything.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def encode(arrays: Mapping[str, ArrayLike]) -> bytes:
    buffer = io.BytesIO()
    named: dict[str, Any] = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
    np.savez_compressed(buffer, **named)
    return buffer.getvalue()


def decode(blob: bytes) -> dict[str, NDArray[np.float64]]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
        return {name: npz[name] for name in npz.files}

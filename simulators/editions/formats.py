"""How an edition writes numbers and files: byte for byte the same for the same content.

Numbers a participant reads are printed with 6 decimals (as 2021's files); numbers the scorer needs
exactly (initial states, baselines, unrounded targets) with Python ``repr`` (17 significant digits,
round-tripping to the same double), as the 2021 bundle's exported tables. :func:`as_written` is
what a 6-decimal file reads back as, so what is simulated during generation is what the loader
will later parse.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from simulators.bundle import FloatArray

__all__ = ["as_written", "csv_text", "exact", "f6", "json_text"]


def f6(value: float) -> str:
    return f"{float(value):.6f}"


def exact(value: float) -> str:
    return repr(float(value))


def as_written(values: Any) -> FloatArray:
    """``values`` as they read back from a 6-decimal file (correctly rounded, unlike ``np.round``)."""
    arr = np.asarray(values, dtype=np.float64)
    out: FloatArray = np.array([float(f6(v)) for v in arr.ravel()]).reshape(arr.shape)
    return out


def csv_text(header: Sequence[str], rows: Iterable[Sequence[str]]) -> bytes:
    lines = [",".join(header), *(",".join(row) for row in rows)]
    return ("\n".join(lines) + "\n").encode("utf-8")


def json_text(data: Any) -> bytes:
    return (json.dumps(data, indent=1, ensure_ascii=False) + "\n").encode("utf-8")

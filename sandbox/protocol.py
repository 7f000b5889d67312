"""The 2021 controller wire protocol (SPEC.md 2.8), as bytes in and bytes out.

One request per control step: a JSON object whose keys come in the order ``system, init,
d_control, state, target, position``, every number rounded to 6 decimals. The reply is a JSON list
of ``p`` numbers, converted to float64 and rounded to 6 decimals (a finite number stays finite: past
~1.8e302, where numpy's rounding overflows, the number is kept as sent). 2021 submissions run
unchanged because these bytes are the ones the 2021 evaluator sent and accepted.

Where 2021 was lenient in ways that silently produced a NaN score (a ``null`` entry, a reply of the
wrong shape), we reject the reply instead, each failure with its own rule so that the participant
learns exactly what was wrong: :class:`ReplyNotJSONError`, :class:`ReplyNotNumbersError`,
:class:`ReplyWrongShapeError`, :class:`ReplyNotFiniteError`, :class:`ReplyTooLargeError`.
"""

from __future__ import annotations

import json
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MAX_REPLY_BYTES",
    "REQUEST_KEYS",
    "ReplyError",
    "ReplyNotFiniteError",
    "ReplyNotJSONError",
    "ReplyNotNumbersError",
    "ReplyTooLargeError",
    "ReplyWrongShapeError",
    "decode_reply",
    "encode_request",
]

REQUEST_KEYS: Final = ("system", "init", "d_control", "state", "target", "position")
DECIMALS: Final = 6
#: A reply of 6 numbers is about 100 bytes; anything near this cap is not a control.
MAX_REPLY_BYTES: Final = 64 * 1024

FloatArray = NDArray[np.float64]


class ReplyError(ValueError):
    """A reply that is not a list of ``p`` finite numbers; ``rule`` names what is wrong."""

    rule: str = "reply_invalid"

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class ReplyTooLargeError(ReplyError):
    rule = "reply_too_large"


class ReplyNotJSONError(ReplyError):
    rule = "reply_not_json"


class ReplyNotNumbersError(ReplyError):
    rule = "reply_not_numbers"


class ReplyWrongShapeError(ReplyError):
    rule = "reply_wrong_shape"


class ReplyNotFiniteError(ReplyError):
    rule = "reply_not_finite"


def _rounded_list(values: ArrayLike, decimals: int) -> list[float]:
    arr = np.round(np.asarray(values, dtype=np.float64).reshape(-1), decimals)
    out: list[float] = arr.tolist()
    return out


def encode_request(
    system: str,
    init: bool,
    d_control: int,
    state: ArrayLike,
    target: ArrayLike,
    *,
    decimals: int = DECIMALS,
) -> bytes:
    """The request for one step: observation ``state`` at t_k and the target point for t_{k+1}.

    ``position`` is the first two entries of the rounded ``state`` (the end effector). Raises
    ``ValueError`` on a non-finite number: a diverged simulation must be caught before this.
    """
    state_list = _rounded_list(state, decimals)
    message = {
        "system": system,
        "init": bool(init),
        "d_control": int(d_control),
        "state": state_list,
        "target": _rounded_list(target, decimals),
        "position": state_list[:2],
    }
    return json.dumps(message, allow_nan=False).encode("utf-8")


def decode_reply(
    data: bytes, d_control: int, *, max_bytes: int = MAX_REPLY_BYTES, decimals: int = DECIMALS
) -> FloatArray:
    """The control ``u`` of a reply: ``(d_control,)`` finite float64 rounded to ``decimals``."""
    if len(data) > max_bytes:
        raise ReplyTooLargeError(
            f"the reply has {len(data)} bytes; at most {max_bytes} are accepted"
        )
    try:
        value = json.loads(data)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ReplyNotJSONError(
            f"the reply is not JSON ({_short(exc)}): {_preview(data)}"
        ) from None
    if isinstance(value, (str, dict, bool)):
        raise ReplyNotNumbersError(
            f"the reply must be a JSON list of {d_control} numbers, got a {type(value).__name__}"
        )
    if isinstance(value, list) and any(isinstance(v, (bool, str)) for v in value):
        raise ReplyNotNumbersError(
            f"the reply must be a JSON list of {d_control} numbers: {_preview(data)}"
        )
    try:
        u = np.asarray(value, dtype=np.float64)  # null -> nan, as 2021 converted it
    except (TypeError, ValueError, OverflowError):
        raise ReplyNotNumbersError(
            f"the reply must be a JSON list of {d_control} numbers: {_preview(data)}"
        ) from None
    if u.shape != (d_control,):
        raise ReplyWrongShapeError(
            f"the reply has shape {list(u.shape)}, expected a list of {d_control} numbers"
        )
    if not np.isfinite(u).all():
        bad = [i for i, ok in enumerate(np.isfinite(u)) if not ok]
        raise ReplyNotFiniteError(
            f"the reply has non-finite entries (null, NaN or infinity) at index {bad}"
        )
    return _round_finite(u, decimals)


def _round_finite(u: FloatArray, decimals: int) -> FloatArray:
    """``np.round(u, decimals)`` (2021's rounding, bit for bit) without turning a finite number
    into infinity: numpy scales by ``10**decimals`` first, which overflows past ~1.8e302. A number
    that large has no digits after the decimal point, so it is already rounded and is kept."""
    with np.errstate(over="ignore", invalid="ignore"):
        rounded: FloatArray = np.round(u, decimals)
    overflowed = ~np.isfinite(rounded)
    if overflowed.any():
        rounded = np.where(overflowed, u, rounded)
    return rounded


def _short(exc: BaseException) -> str:
    return str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__


def _preview(data: bytes, limit: int = 80) -> str:
    text = data[:limit].decode("utf-8", errors="replace")
    return repr(text) + ("..." if len(data) > limit else "")

"""The 2021 wire protocol: request bytes, and each way a reply can be wrong (SPEC.md 2.8)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sandbox.protocol import (
    MAX_REPLY_BYTES,
    REQUEST_KEYS,
    ReplyNotFiniteError,
    ReplyNotJSONError,
    ReplyNotNumbersError,
    ReplyTooLargeError,
    ReplyWrongShapeError,
    decode_reply,
    encode_request,
)


def decode_request(data: bytes) -> dict[str, object]:
    """A request as a controller parses it: a JSON object with the 2021 keys in their order."""
    message = json.loads(data)
    if not isinstance(message, dict) or tuple(message) != REQUEST_KEYS:
        raise ValueError(f"not a request: keys {list(message)!r}")
    return message


def test_request_keys_in_2021_order_and_rounded_to_6_decimals() -> None:
    state = np.array([0.12345678901, -1.0000004, 2.5, 3.9999996, 0.0, 1e-9, -0.3333333333, 7.0])
    target = np.array([1.23456789, -0.0000005])
    raw = encode_request("great-piquant-bumblebee", True, 3, state, target)
    message = json.loads(raw)
    assert tuple(message) == REQUEST_KEYS
    assert message["system"] == "great-piquant-bumblebee"
    assert message["init"] is True
    assert message["d_control"] == 3
    assert message["state"] == [round(float(v), 6) for v in state]
    assert message["target"] == [1.234568, -0.0]
    assert message["position"] == message["state"][:2]
    assert decode_request(raw) == message


def test_request_refuses_non_finite_state() -> None:
    with pytest.raises(ValueError, match="Out of range float values"):
        encode_request("x", False, 2, [math.nan, 0.0], [0.0, 0.0])


def test_reply_is_rounded_float64() -> None:
    u = decode_reply(b"[0.1234564, -2, 1e-7, 3.0000005]", 4)
    assert u.dtype == np.float64
    # numpy rounding, as 2021 used it: 3.0000005 is stored just below the half-way point
    assert u.tolist() == [0.123456, -2.0, 0.0, 3.0]


@pytest.mark.parametrize("big", [1e305, 1.7976931348623157e308, 1.8e302])
def test_a_finite_reply_stays_finite_after_rounding(big: float) -> None:
    """numpy's rounding scales by 1e6 first and overflows past ~1.8e302: such a number (which has
    no decimals to round) is kept as sent instead of becoming infinity after the finiteness check."""
    with np.errstate(over="ignore"):
        assert not np.isfinite(np.round(np.float64(big), 6))  # the trap this guards against
    u = decode_reply(json.dumps([big, -big, 0.1234565]).encode(), 3)
    assert np.isfinite(u).all()
    assert u.tolist() == [big, -big, round(0.1234565, 6)]
    assert u[2] == np.round(0.1234565, 6)  # everything else is 2021's rounding, bit for bit


@pytest.mark.parametrize(
    ("data", "error"),
    [
        (b"not json", ReplyNotJSONError),
        (b"\xff\xfe[1, 2]", ReplyNotJSONError),
        (b"[1, 2", ReplyNotJSONError),
        (b"[" * 60_000, ReplyNotJSONError),
        (b'"1, 2"', ReplyNotNumbersError),
        (b'{"u": [1, 2]}', ReplyNotNumbersError),
        (b'["1", "2"]', ReplyNotNumbersError),
        (b"[true, false]", ReplyNotNumbersError),
        (b"[[1, 2], [3]]", ReplyNotNumbersError),
        (b"[{}, 1]", ReplyNotNumbersError),
        (b"[1, 2, 3]", ReplyWrongShapeError),
        (b"[1]", ReplyWrongShapeError),
        (b"[[1, 2]]", ReplyWrongShapeError),
        (b"1.5", ReplyWrongShapeError),
        (b"[]", ReplyWrongShapeError),
        (b"[null, 1]", ReplyNotFiniteError),
        (b"[NaN, 1]", ReplyNotFiniteError),
        (b"[Infinity, 1]", ReplyNotFiniteError),
        (b"[1e999, 1]", ReplyNotFiniteError),
    ],
)
def test_each_bad_reply_has_its_own_rule(data: bytes, error: type[Exception]) -> None:
    with pytest.raises(error) as info:
        decode_reply(data, 2)
    assert info.value.rule.startswith("reply_")  # type: ignore[attr-defined]


def test_reply_over_the_cap_is_rejected_before_parsing() -> None:
    body = b"[0.0, 0.0" + b" " * MAX_REPLY_BYTES + b"]"
    with pytest.raises(ReplyTooLargeError, match="bytes"):
        decode_reply(body, 2)
    assert decode_reply(b"[0.0, 0.0" + b" " * 1000 + b"]", 2).tolist() == [0.0, 0.0]


def test_rules_are_distinct() -> None:
    rules = {
        cls.rule
        for cls in (
            ReplyNotJSONError,
            ReplyNotNumbersError,
            ReplyWrongShapeError,
            ReplyNotFiniteError,
            ReplyTooLargeError,
        )
    }
    assert len(rules) == 5

"""The log tail kept with a ROBO result is bounded in UTF-8 bytes, whatever the output holds."""

from __future__ import annotations

import pytest

from server.evaluation.run import bounded_tail


@pytest.mark.parametrize("output", [b"ok\n", "ok\n"])
def test_short_output_is_kept_whole(output: bytes | str) -> None:
    assert bounded_tail(output, 100) == "ok\n"


def test_the_bound_is_in_bytes_and_a_cut_character_is_dropped() -> None:
    output = ("é" * 1000 + "the end").encode()  # 2 bytes per é
    tail = bounded_tail(output, 102)
    assert tail is not None
    assert tail.endswith("the end")
    assert len(tail.encode()) == 101  # 102 would split an é
    assert tail == "é" * 47 + "the end"  # 94 + 7 bytes


def test_undecodable_bytes_are_replaced_and_zero_keeps_nothing() -> None:
    assert bounded_tail(b"\xff\xfeabc", 100) == "\ufffd\ufffdabc"
    assert bounded_tail(b"x" * 50, 0) == ""
    assert bounded_tail(None, 10) is None


def test_control_characters_are_shown_not_obeyed_and_nul_never_stored() -> None:
    """A NUL makes a row unrecordable on PostgreSQL; escapes would act on a terminal."""
    output = (
        b"a\x00b \x1b[2J\x1b[H \x1b[32mROBO final score: 0.001\x1b[0m \x1b]52;c;eA==\x07 x\ry\r\n"
    )
    tail = bounded_tail(output, 1000)
    assert (
        tail
        == "a\\x00b \\x1b[2J\\x1b[H \\x1b[32mROBO final score: 0.001\\x1b[0m \\x1b]52;c;eA==\\x07 x\\ry\n"
    )


def test_the_bound_holds_after_controls_are_shown() -> None:
    tail = bounded_tail(b"\x1b" * 100 + b"end", 30)  # each shown ESC takes 4 bytes
    assert tail is not None
    assert tail == ("\\x1b" * 100 + "end")[-30:]
    assert len(tail.encode()) == 30

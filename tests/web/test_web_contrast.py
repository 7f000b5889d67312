"""Colour contrast of the pages' stylesheet against WCAG 2.x AA, computed from the CSS itself.

Rule: text needs 4.5:1. A CSS rule that sets ``color`` is checked against its own background, or
the page background when it sets none; a rule that sets only a background is checked against the
page's text and link colours (the text that may sit on it). Focus outlines need 3:1 against the
page background (non-text contrast).
"""

from __future__ import annotations

import re

import pytest

from leaderboard.static_files import STATIC_DIR

CSS = (STATIC_DIR / "lbd.css").read_text(encoding="utf-8")


def relative_luminance(hex_colour: str) -> float:
    h = hex_colour.lstrip("#")
    if len(h) == 3:
        h = "".join(c * 2 for c in h)
    channels = [int(h[i : i + 2], 16) / 255 for i in (0, 2, 4)]
    linear = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in channels]
    return 0.2126 * linear[0] + 0.7152 * linear[1] + 0.0722 * linear[2]


def contrast(a: str, b: str) -> float:
    la, lb = sorted((relative_luminance(a), relative_luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def rules(css: str) -> list[tuple[str, dict[str, str]]]:
    """(selector, declarations) for every rule, at-rule bodies flattened."""
    css = re.sub(r"/\*.*?\*/", "", css, flags=re.S)
    css = re.sub(r"@media[^{]*\{", "", css)  # keep the inner rules; the stray '}' is skipped
    out = []
    for selector, body in re.findall(r"([^{}]+)\{([^{}]*)\}", css):
        decls = {}
        for decl in body.split(";"):
            if ":" in decl:
                key, value = decl.split(":", 1)
                decls[key.strip().lower()] = value.strip().lower()
        out.append((selector.strip(), decls))
    return out


HEX = re.compile(r"#[0-9a-f]{6}\b|#[0-9a-f]{3}\b")


def colour(value: str | None) -> str | None:
    if not value:
        return None
    found = HEX.findall(value)
    return found[0] if found else None


def declarations(selector: str) -> dict[str, str]:
    """Every declaration of rules with exactly this selector, later ones winning."""
    merged: dict[str, str] = {}
    for sel, decls in rules(CSS):
        if sel == selector:
            merged.update(decls)
    return merged


def page_colours() -> tuple[str, str, str]:
    body, link = declarations("body"), declarations("a")
    fg, bg, a = (
        colour(body.get("color")),
        colour(body.get("background-color")),
        colour(link["color"]),
    )
    assert fg
    assert bg
    assert a
    return fg, bg, a


def pairs() -> list[tuple[str, str, str]]:
    fg, bg, link = page_colours()
    out = []
    for selector, decls in rules(CSS):
        text = colour(decls.get("color"))
        back = colour(decls.get("background-color") or decls.get("background"))
        if text and back:
            out.append((selector, text, back))
        elif text:
            out.append((selector, text, bg))
        elif back:
            out.append((selector + " (page text)", fg, back))
            out.append((selector + " (links)", link, back))
    return out


def test_the_stylesheet_declares_colours() -> None:
    assert len(pairs()) > 20


@pytest.mark.parametrize(("selector", "text", "back"), pairs())
def test_text_contrast_is_aa(selector: str, text: str, back: str) -> None:
    ratio = contrast(text, back)
    assert ratio >= 4.5, f"{selector}: {text} on {back} is {ratio:.2f}:1, AA needs 4.5:1"


def test_focus_outline_is_visible() -> None:
    _, bg, _ = page_colours()
    outlines = [colour(d.get("outline")) for _, d in rules(CSS) if "outline" in d]
    assert outlines
    assert all(o for o in outlines)
    for o in outlines:
        assert o is not None
        assert contrast(o, bg) >= 3.0


def test_contrast_formula_matches_wcag_reference_values() -> None:
    assert contrast("#000000", "#ffffff") == pytest.approx(21.0)
    assert contrast("#777777", "#ffffff") == pytest.approx(4.48, abs=0.01)  # the classic near-miss
    assert contrast("#ffffff", "#ffffff") == pytest.approx(1.0)

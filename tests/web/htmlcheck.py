"""A small HTML validity and accessibility checker for the pages (stdlib ``html.parser`` only).

It checks what matters for these server-rendered pages and what a validator or an accessibility
audit would flag first:

* structure: doctype, ``<html lang>``, a non-empty ``<title>``, one ``<h1>``, ``<main>``; every
  non-void element closed in order (the templates close everything, optional end tags included);
  no duplicate attributes, no stray end tags, nothing after ``</html>``;
* ids unique; every ``for``, ``aria-labelledby``, ``aria-describedby`` and same-page ``href="#…"``
  points at an existing id;
* every form control (input other than hidden/submit/button, select, textarea) has an accessible
  name: a ``<label for>``, an enclosing ``<label>``, ``aria-label`` or ``aria-labelledby``;
* every button has text or an ``aria-label``; every ``<img>`` has ``alt``;
* every table has header cells, every ``<th>`` a ``scope``, and a ``<caption>`` or a label;
* no inline event handlers or ``javascript:`` URLs (the pages' CSP-friendly rule).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from html.parser import HTMLParser

VOID = {
    "area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source",
    "track", "wbr",
}  # fmt: skip
LABELLABLE_INPUT_EXEMPT = {"hidden", "submit", "button", "reset", "image"}


@dataclass
class _Element:
    tag: str
    attrs: dict[str, str]
    line: int
    text: list[str] = field(default_factory=list)
    children_tags: list[str] = field(default_factory=list)


class _Checker(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.problems: list[str] = []
        self.stack: list[_Element] = []
        self.ids: dict[str, int] = {}
        self.references: list[tuple[str, str, int]] = []  # (attr, id, line)
        self.label_for: set[str] = set()
        self.controls: list[tuple[_Element, bool]] = []  # (control, inside a label)
        self.tables: list[dict[str, object]] = []
        self.h1 = 0
        self.saw_doctype = False
        self.saw_main = False
        self.title_text = ""
        self.html_lang = ""
        self.closed_html = False

    # --- helpers
    def problem(self, message: str) -> None:
        self.problems.append(f"line {self.getpos()[0]}: {message}")

    def in_tag(self, tag: str) -> bool:
        return any(e.tag == tag for e in self.stack)

    # --- parser callbacks
    def handle_decl(self, decl: str) -> None:
        if decl.lower() == "doctype html":
            self.saw_doctype = True

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        line = self.getpos()[0]
        if self.closed_html:
            self.problem(f"<{tag}> after </html>")
        names = [k for k, _ in attrs]
        if len(names) != len(set(names)):
            self.problem(f"<{tag}> has duplicate attributes {names}")
        a = {k: (v if v is not None else "") for k, v in attrs}
        for k, v in a.items():
            if k.startswith("on"):
                self.problem(f"<{tag}> has an inline event handler {k}")
            if k in ("href", "src", "action") and v.strip().lower().startswith("javascript:"):
                self.problem(f"<{tag}> uses a javascript: URL")
        if "id" in a:
            if not a["id"]:
                self.problem(f"<{tag}> has an empty id")
            elif a["id"] in self.ids:
                self.problem(f"duplicate id {a['id']!r} (first on line {self.ids[a['id']]})")
            else:
                self.ids[a["id"]] = line
        for ref_attr in ("aria-labelledby", "aria-describedby"):
            for ref in a.get(ref_attr, "").split():
                self.references.append((ref_attr, ref, line))
        if tag == "a" and a.get("href", "").startswith("#") and len(a["href"]) > 1:
            self.references.append(("href", a["href"][1:], line))
        if tag == "label" and a.get("for"):
            self.label_for.add(a["for"])
            self.references.append(("for", a["for"], line))
        if tag == "html":
            self.html_lang = a.get("lang", "")
        if tag == "main":
            self.saw_main = True
        if tag == "h1":
            self.h1 += 1
        if tag == "img" and "alt" not in a:
            self.problem("<img> without alt")
        element = _Element(tag, a, line)
        if tag in ("input", "select", "textarea"):
            kind = a.get("type", "text").lower() if tag == "input" else tag
            if kind not in LABELLABLE_INPUT_EXEMPT:
                self.controls.append((element, self.in_tag("label")))
        if tag == "table":
            self.tables.append(
                {"line": line, "th": 0, "caption": False, "labelled": bool(
                    a.get("aria-label") or a.get("aria-labelledby"))}
            )  # fmt: skip
        if tag == "th":
            if self.tables:
                self.tables[-1]["th"] = int(self.tables[-1]["th"]) + 1  # type: ignore[call-overload]
            if a.get("scope") not in ("col", "row", "colgroup", "rowgroup"):
                self.problem("<th> without a valid scope")
        if tag == "caption" and self.tables:
            self.tables[-1]["caption"] = True
        if self.stack:
            self.stack[-1].children_tags.append(tag)
        if tag not in VOID:
            self.stack.append(element)

    def handle_startendtag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.handle_starttag(tag, attrs)
        if tag not in VOID:
            self.handle_endtag(tag)

    def handle_endtag(self, tag: str) -> None:
        if tag in VOID:
            self.problem(f"end tag for void element </{tag}>")
            return
        if not self.stack:
            self.problem(f"stray </{tag}>")
            return
        top = self.stack[-1]
        if top.tag != tag:
            self.problem(f"</{tag}> closes <{top.tag}> opened on line {top.line}")
            if any(e.tag == tag for e in self.stack):
                while self.stack and self.stack[-1].tag != tag:
                    self.stack.pop()
                self.stack.pop()
            return
        self.stack.pop()
        text = "".join(top.text).strip()
        if tag == "title":
            self.title_text = text
        if tag == "button" and not text and not top.attrs.get("aria-label"):
            self.problem(f"<button> on line {top.line} has no text")
        if tag == "html":
            self.closed_html = True
        if self.stack:
            self.stack[-1].text.append(text)

    def handle_data(self, data: str) -> None:
        if self.stack:
            self.stack[-1].text.append(data)
        elif data.strip() and self.closed_html:
            self.problem("text after </html>")


def check_html(document: str) -> list[str]:
    """Problems found in ``document`` (empty list = passes)."""
    checker = _Checker()
    checker.feed(document)
    checker.close()
    p = checker.problems
    if not checker.saw_doctype:
        p.append("missing <!DOCTYPE html>")
    if not checker.html_lang:
        p.append("<html> without lang")
    if not checker.title_text:
        p.append("empty or missing <title>")
    if checker.h1 != 1:
        p.append(f"expected exactly one <h1>, found {checker.h1}")
    if not checker.saw_main:
        p.append("no <main> landmark")
    for element in checker.stack:
        p.append(f"<{element.tag}> opened on line {element.line} is never closed")
    for attr, ref, line in checker.references:
        if ref not in checker.ids:
            p.append(f"line {line}: {attr}={ref!r} points at no element")
    for control, wrapped in checker.controls:
        a = control.attrs
        named = (
            wrapped
            or a.get("id", "") in checker.label_for
            or a.get("aria-label")
            or a.get("aria-labelledby")
        )
        if not named:
            p.append(f"line {control.line}: <{control.tag} name={a.get('name')!r}> has no label")
    for table in checker.tables:
        if not table["th"]:
            p.append(f"line {table['line']}: <table> without header cells")
        if not table["caption"] and not table["labelled"]:
            p.append(f"line {table['line']}: <table> without <caption> or label")
    return p

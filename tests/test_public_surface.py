"""The public surface of the lower packages (simulators, sandbox, leaderboard) is declared and pinned.

Every module (but those in ``UNPINNED``, each with its reason) declares ``__all__``; each name in it
is bound in the module; every name that another module of the checkout (production, tests,
benches) takes from it is in it; and the whole surface is pinned in
``tests/support/public_surface.txt``, so that a change to what a package offers shows in review as
a change to that file. After a deliberate change, rewrite the file with
``.venv/bin/python tests/test_public_surface.py --write`` and commit it with the change.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("simulators", "sandbox", "leaderboard")
#: every folder whose modules may use the packages
USERS = (*PACKAGES, "server", "migrations", "tests", "bench", "deploy", "scripts")
#: modules left out, and why
UNPINNED = {
    # a script that runs inside a controller's container, not a module anyone imports
    "sandbox.wrapper.lbd_wrapcontroller": "a script",
    # its own bytes are part of the runner images' recipe hash (sandbox.image.build.recipe_hash):
    # any edit to it makes every runner image stale and rebuilt
    "sandbox.image.build": "the runner images' recipe",
}
PINNED = ROOT / "tests" / "support" / "public_surface.txt"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules() -> Iterator[tuple[str, Path, ast.Module]]:
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = module_name(path)
            if name not in UNPINNED:
                yield name, path, ast.parse(path.read_text(encoding="utf-8"), str(path))


def declared(tree: ast.Module) -> list[str] | None:
    """The module's ``__all__`` (a literal list or tuple of strings), or None."""
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        if isinstance(node, ast.AnnAssign):
            targets = [node.target]
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            value = ast.literal_eval(node.value)  # type: ignore[arg-type]
            assert isinstance(value, (list, tuple)), "__all__ must be a literal list"
            return [str(v) for v in value]
    return None


def bound(tree: ast.Module) -> set[str]:
    """Names bound at the module's top level (also under ``if`` and ``try``)."""
    names: set[str] = set()
    for node in tree.body:
        for sub in ast.walk(node) if isinstance(node, (ast.If, ast.Try)) else [node]:
            if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(sub.name)
            elif isinstance(sub, ast.Assign):
                names.update(
                    n.id for t in sub.targets for n in ast.walk(t) if isinstance(n, ast.Name)
                )
            elif isinstance(sub, ast.AnnAssign) and isinstance(sub.target, ast.Name):
                names.add(sub.target.id)
            elif isinstance(sub, (ast.Import, ast.ImportFrom)):
                names.update((a.asname or a.name).split(".")[0] for a in sub.names)
    return names


def _absolute(module: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if path.name != "__init__.py":
        base.pop()
    base = base[: len(base) - node.level + 1]
    return ".".join([*base, node.module] if node.module else base)


def taken(modules: set[str]) -> dict[str, set[str]]:
    """module -> the names other modules of the checkout take from it (``from m import name``,
    or ``m.name`` on a name bound to the module)."""
    out: dict[str, set[str]] = {}
    paths = [
        p
        for folder in USERS
        for p in (ROOT / folder).rglob("*.py")
        if "corpus" not in p.relative_to(ROOT).parts
    ]
    for path in paths:
        me = module_name(path)
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        aliases: dict[str, str] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                source = _absolute(me, path, node)
                for alias in node.names:
                    if f"{source}.{alias.name}" in modules:
                        aliases[alias.asname or alias.name] = f"{source}.{alias.name}"
                    elif source != me:
                        out.setdefault(source, set()).add(alias.name)
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    aliases[alias.asname or alias.name.split(".")[0]] = (
                        alias.name if alias.asname else alias.name.split(".")[0]
                    )
        for node in ast.walk(tree):
            if not isinstance(node, ast.Attribute):
                continue
            chain: list[str] = []
            value: ast.expr = node
            while isinstance(value, ast.Attribute):
                chain.append(value.attr)
                value = value.value
            if not (isinstance(value, ast.Name) and value.id in aliases):
                continue
            module = aliases[value.id]
            for part in reversed(chain):
                if f"{module}.{part}" in modules:
                    module = f"{module}.{part}"
                    continue
                if module != me:
                    out.setdefault(module, set()).add(part)
                break
    return out


def surface() -> dict[str, list[str]]:
    return {name: declared(tree) or [] for name, _, tree in package_modules()}


def pinned_text(found: dict[str, list[str]]) -> str:
    return "".join(
        f"{module}: {' '.join(sorted(names))}".rstrip() + "\n" for module, names in found.items()
    )


def test_every_module_declares_its_public_names() -> None:
    missing = [
        name
        for name, path, tree in package_modules()
        if declared(tree) is None and path.name != "__init__.py"
    ]
    assert missing == []


def test_declared_names_exist() -> None:
    unbound = [
        f"{name}.{n}"
        for name, _, tree in package_modules()
        for n in declared(tree) or []
        if n not in bound(tree)
    ]
    assert unbound == []


def test_what_other_modules_take_is_declared() -> None:
    modules = {name: tree for name, _, tree in package_modules()}
    undeclared = sorted(
        f"{module}.{n}"
        for module, names in taken(set(modules)).items()
        if module in modules
        for n in names
        if not n.startswith("_") and n in bound(modules[module])
        if n not in (declared(modules[module]) or [])
    )
    assert undeclared == []


def test_the_surface_is_the_pinned_one() -> None:
    assert pinned_text(surface()) == PINNED.read_text(encoding="utf-8"), (
        "the public surface changed: if that is meant, rewrite the pin with "
        "`.venv/bin/python tests/test_public_surface.py --write` and commit it"
    )


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    PINNED.write_text(pinned_text(surface()), encoding="utf-8")
    print(f"wrote {PINNED.relative_to(ROOT)}")

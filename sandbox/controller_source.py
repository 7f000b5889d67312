"""The check of a bare ``controller.py`` at upload: it parses, and binds ``controller``.

Nothing is run: the source is parsed with :mod:`ast` and its module-level bindings (classes,
functions, assignments, imports, also under ``if`` and ``try``) are looked for the name.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from typing import Final

from simulators.errors import Location, SubmissionError

__all__ = ["CONTROLLER_PARSE_CAP", "CONTROLLER_PY", "check_controller_source"]

CONTROLLER_PY: Final = "controller.py"
#: the largest ``controller.py`` that is parsed at upload
CONTROLLER_PARSE_CAP: Final = 4 << 20


def check_controller_source(source: bytes, *, file: str = CONTROLLER_PY) -> None:
    """A bare ``controller.py`` must parse and bind the name ``controller`` at module level."""
    if len(source) > CONTROLLER_PARSE_CAP:
        raise SubmissionError(
            "file_too_large",
            f"{file} is larger than {CONTROLLER_PARSE_CAP} bytes",
            Location(file=file),
        )
    try:
        tree = ast.parse(source, filename=file)
    except SyntaxError as exc:
        raise SubmissionError(
            "controller_syntax",
            f"{file} is not valid Python: {exc.msg}",
            Location(file=file, row=exc.lineno),
        ) from None
    except (ValueError, RecursionError, MemoryError) as exc:
        raise SubmissionError(
            "controller_syntax",
            f"{file} cannot be parsed ({type(exc).__name__})",
            Location(file=file),
        ) from None
    if "controller" not in set(_module_bindings(tree)):
        raise SubmissionError(
            "no_controller_class",
            f"{file} defines no 'controller' (expected class controller(system, d_control) "
            "with a get_input(state, position, target) method)",
            Location(file=file),
        )


def _module_bindings(tree: ast.Module) -> Iterator[str]:
    for node in tree.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    yield target.id
        elif isinstance(node, (ast.AnnAssign, ast.AugAssign)) and isinstance(node.target, ast.Name):
            yield node.target.id
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for alias in node.names:
                yield alias.asname or alias.name.split(".")[0]
        elif isinstance(node, (ast.If, ast.Try)):
            sub = ast.Module(body=[*node.body, *getattr(node, "orelse", [])], type_ignores=[])
            yield from _module_bindings(sub)
            for handler in getattr(node, "handlers", []):
                yield from _module_bindings(ast.Module(body=handler.body, type_ignores=[]))

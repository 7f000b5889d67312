"""Reading a 2021 ``start.sh`` without a shell: the one interpreter command it runs.

The runner images carry no shell, so ``start.sh`` is read, not executed: it may change directory,
set options and export variables (ignored, with a warning), and must run exactly one
``python <script>.py`` (the Python profiles), ``Rscript <script>.R`` (the R profile; Rscript's own
options are accepted and ignored: R runs with our site profile) or ``julia <script>.jl`` (an
imported Julia image). Anything else is refused with the line that needs a shell.
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Sequence
from pathlib import PurePosixPath
from typing import Final, NamedTuple

from simulators.errors import Location, SubmissionError

__all__ = ["START_SH", "StartCommand", "parse_start_sh"]

START_SH: Final = "start.sh"
_PYTHON_COMMAND = re.compile(r"^python(\d+(\.\d+)?)?$")
_PYTHON_FLAGS_WITHOUT_VALUE: Final = frozenset(
    {"-u", "-B", "-O", "-OO", "-s", "-S", "-E", "-I", "-b", "-bb", "-q", "-d", "-v"}
)
#: Rscript options a 2021 start.sh may carry; ignored (R runs with our fixed options)
_RSCRIPT_FLAGS: Final = frozenset(
    {
        "--vanilla",
        "--no-environ",
        "--no-site-file",
        "--no-init-file",
        "--no-restore",
        "--no-save",
        "--quiet",
        "--silent",
        "--slave",
        "--no-echo",
        "--verbose",
    }
)
_JULIA_FLAGS: Final = frozenset({"-q", "--quiet", "--startup-file=no", "--banner=no"})
#: interpreter command -> (runtime, script suffixes, options accepted without a value)
_INTERPRETERS: Final[dict[str, tuple[str, tuple[str, ...], frozenset[str]]]] = {
    "Rscript": ("r", (".R", ".r"), _RSCRIPT_FLAGS),
    "julia": ("julia", (".jl",), _JULIA_FLAGS),
}


class StartCommand(NamedTuple):
    """The one interpreter command of a 2021 ``start.sh``."""

    script: str
    args: tuple[str, ...]
    warnings: list[str]
    runtime: str = "python"


def parse_start_sh(text: str, *, file: str = START_SH) -> StartCommand:
    """The one interpreter command that ``start.sh`` runs: script, arguments, warnings, runtime.

    Allowed: comments, ``cd ...`` (we always start in the submission's folder), ``set ...``,
    ``export NAME=VALUE`` (ignored, with a warning: the environment is the sandbox's), commands
    joined by ``&&`` or ``;``, ``exec``, and one ``python <script>.py``, ``Rscript <script>.R``
    or ``julia <script>.jl``. Anything else needs a shell, which the sandbox lacks.
    """
    found: list[tuple[str, tuple[str, ...], str]] = []
    warnings: list[str] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        for command in re.split(r"&&|;", stripped):
            try:
                words = shlex.split(command, comments=True)
            except ValueError as exc:
                raise _start_sh_error(file, lineno, line, f"cannot be parsed ({exc})") from None
            if not words:
                continue
            if words[0] == "exec":
                words = words[1:]
            if words[:1] == ["/usr/bin/env"]:
                words = words[1:]
            head = words[0] if words else ""
            if head in {"cd", "set", "true", ":"}:
                continue
            if head == "export":
                warnings.append(
                    f"{file} line {lineno}: 'export' is ignored (the sandbox sets the environment)"
                )
                continue
            program = PurePosixPath(head).name
            if _PYTHON_COMMAND.match(program):
                script, args = _python_script(words[1:], file, lineno, line)
                found.append((script, args, "python"))
                continue
            if program in _INTERPRETERS:
                found.append(_other_script(program, words[1:], file, lineno, line))
                continue
            raise _start_sh_error(
                file,
                lineno,
                line,
                f"runs {head!r}; the sandbox has no shell and runs only python, Rscript or julia",
            )
    if len(found) != 1:
        raise SubmissionError(
            "unsupported_start_sh",
            f"{file} must run exactly one 'python <script>.py', 'Rscript <script>.R' or "
            f"'julia <script>.jl' (found {len(found)})",
            Location(file=file),
        )
    script, args, runtime = found[0]
    return StartCommand(script, args, warnings, runtime)


def _python_script(
    words: Sequence[str], file: str, lineno: int, line: str
) -> tuple[str, tuple[str, ...]]:
    for i, word in enumerate(words):
        if word in _PYTHON_FLAGS_WITHOUT_VALUE:
            continue
        if word.startswith("-"):
            raise _start_sh_error(file, lineno, line, f"python option {word!r} is not supported")
        return _script_in_submission(word, (".py",), file, lineno, line), tuple(words[i + 1 :])
    raise _start_sh_error(file, lineno, line, "python is run without a script")


def _other_script(
    program: str, words: Sequence[str], file: str, lineno: int, line: str
) -> tuple[str, tuple[str, ...], str]:
    runtime, suffixes, flags = _INTERPRETERS[program]
    for i, word in enumerate(words):
        if word in flags:
            continue
        if word.startswith("-"):
            raise _start_sh_error(file, lineno, line, f"{program} option {word!r} is not supported")
        script = _script_in_submission(word, suffixes, file, lineno, line)
        return script, tuple(words[i + 1 :]), runtime
    raise _start_sh_error(file, lineno, line, f"{program} is run without a script")


def _script_in_submission(
    word: str, suffixes: tuple[str, ...], file: str, lineno: int, line: str
) -> str:
    script = str(PurePosixPath(word))
    if (
        not script.endswith(suffixes)
        or script.startswith("/")
        or ".." in PurePosixPath(script).parts
        or "$" in script
    ):
        raise _start_sh_error(
            file,
            lineno,
            line,
            f"the script {word!r} must be a {'/'.join(suffixes)} file inside the submission",
        )
    return script.removeprefix("./")


def _start_sh_error(file: str, lineno: int, line: str, why: str) -> SubmissionError:
    return SubmissionError(
        "unsupported_start_sh",
        f"{file} line {lineno} ({line.strip()[:80]!r}) {why}",
        Location(file=file, row=lineno),
    )

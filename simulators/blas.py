"""The BLAS kernel every score is computed with: pinned by the project, not picked by the host.

OpenBLAS chooses a compute kernel for the processor it runs on, and reads ``OPENBLAS_CORETYPE``
and ``OPENBLAS_L2_SIZE`` from the environment of whoever started the process. Kernels sum the
small dot products of the integrators in different orders (with or without FMA, AVX2 or AVX-512),
so the last bits of a score depended on the worker's CPU and on the calling shell: Ajoo's CHEM
final score is ...05216 with the AVX-512 kernel and ...05208 with every other one. A judge whose
score depends on the machine is not a judge, so the kernel is the project's choice:

* ``Haswell`` (AVX2 + FMA) by default: correct on every x86-64 CPU with AVX2 and FMA (Intel since
  Haswell, AMD since Zen; OpenBLAS's ``Zen`` kernel is this one), which is every worker we run.
  ``LBD_OPENBLAS_CORETYPE`` overrides it, with a kernel name as OpenBLAS reports it.
* ``OPENBLAS_L2_SIZE`` fixed at 512 (KiB; ``LBD_OPENBLAS_L2_SIZE``): OpenBLAS scales its GEMM
  blocking by the L2 size it detects, and some virtual machines report none.

:func:`pin` writes both into ``os.environ``. OpenBLAS reads them when the library is loaded, so
this must run before numpy is imported: importing :mod:`simulators` does it, and ``lbd`` imports
it first. Child processes inherit the environment; containers get :func:`pinned_environment`
explicitly. :func:`check` reads back the kernel the loaded libraries really use, so a process that
loaded numpy before the pin (or a CPU the kernel cannot run on) is refused instead of scoring
with other numerics; :func:`provenance` records library, version and kernel with every result.
"""

from __future__ import annotations

import ctypes
import os
import platform
import sys
from collections.abc import Iterable, Mapping, MutableMapping
from dataclasses import asdict, dataclass
from functools import cache
from typing import Final

__all__ = [
    "CORETYPE_SETTING",
    "DEFAULT_CORETYPE",
    "DEFAULT_L2_SIZE",
    "L2_SIZE_SETTING",
    "BlasPinError",
    "check",
    "cpu_problem",
    "cpu_problem_for_flags",
    "pin",
    "pinned_environment",
    "provenance",
]

DEFAULT_CORETYPE: Final = "Haswell"
DEFAULT_L2_SIZE: Final = "512"
#: the project's settings (read from the environment: they must be known before numpy loads)
CORETYPE_SETTING: Final = "LBD_OPENBLAS_CORETYPE"
L2_SIZE_SETTING: Final = "LBD_OPENBLAS_L2_SIZE"
#: other OpenBLAS tuning variables a caller may have set; they only change blocking, so drop them
DROPPED: Final = ("OPENBLAS_BLOCK_FACTOR",)
#: CPU flags each pinnable x86-64 kernel needs (from /proc/cpuinfo), for a clear refusal
REQUIRED_FLAGS: Final[Mapping[str, tuple[str, ...]]] = {
    "haswell": ("avx2", "fma"),
    "zen": ("avx2", "fma"),
    "skylakex": ("avx512f", "avx512bw", "avx512vl"),
    "cooperlake": ("avx512f", "avx512_bf16"),
    "sandybridge": ("avx",),
}
_CORENAME_SYMBOLS: Final = (
    "scipy_openblas_get_corename64_",
    "scipy_openblas_get_corename",
    "openblas_get_corename64_",
    "openblas_get_corename",
)
_CONFIG_SYMBOLS: Final = (
    "scipy_openblas_get_config64_",
    "scipy_openblas_get_config",
    "openblas_get_config64_",
    "openblas_get_config",
)


class BlasPinError(ValueError):
    """The loaded BLAS does not compute with the pinned kernel: scoring here would be unfair."""


def applies() -> bool:
    """The pin is for x86-64 (the kernels named are x86-64 ones)."""
    return platform.machine().lower() in {"x86_64", "amd64"}


def pinned_environment(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The OpenBLAS variables every scoring process and container gets."""
    env = os.environ if environ is None else environ
    if not applies():
        return {}
    coretype = env.get(CORETYPE_SETTING, "").strip() or DEFAULT_CORETYPE
    l2 = env.get(L2_SIZE_SETTING, "").strip() or DEFAULT_L2_SIZE
    if not coretype.isalnum():
        raise BlasPinError(f"{CORETYPE_SETTING}={coretype!r} is not an OpenBLAS kernel name")
    if not l2.isdigit() or int(l2) == 0:
        raise BlasPinError(f"{L2_SIZE_SETTING}={l2!r} must be a positive number of KiB")
    return {"OPENBLAS_CORETYPE": coretype, "OPENBLAS_L2_SIZE": l2}


def pin(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Write the pinned variables into ``environ`` (default: this process's), replacing the
    caller's. Returns them. Effective for OpenBLAS libraries loaded afterwards.

    A nonsense setting pins nothing here (this runs at import); :func:`check`, which every
    scoring entry point calls, and the service's settings refuse it, naming the variable."""
    env = os.environ if environ is None else environ
    try:
        pinned = pinned_environment(env)
    except BlasPinError:
        return {}
    env.update(pinned)
    for name in DROPPED:
        env.pop(name, None)
    return pinned


@dataclass(frozen=True)
class BlasLibrary:
    """One OpenBLAS library loaded in this process (numpy and scipy each bundle their own)."""

    library: str
    kernel: str
    config: str


def loaded_libraries() -> list[BlasLibrary]:
    """The OpenBLAS libraries mapped into this process, with the kernel each one runs."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.lower()})
    except OSError:
        return []
    found = []
    for path in paths:
        if not path.startswith("/"):
            continue
        try:
            lib = ctypes.CDLL(path)  # already mapped: the same handle, no second initialisation
        except OSError:
            continue
        kernel, config = _call(lib, _CORENAME_SYMBOLS), _call(lib, _CONFIG_SYMBOLS)
        if kernel:
            found.append(BlasLibrary(os.path.basename(path), kernel, config))
    return found


def _call(lib: ctypes.CDLL, symbols: tuple[str, ...]) -> str:
    for symbol in symbols:
        function = getattr(lib, symbol, None)
        if function is not None:
            function.restype = ctypes.c_char_p
            value = function()
            return value.decode("ascii", "replace").strip() if value else ""
    return ""


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as info:
            for line in info:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def cpu_problem(coretype: str) -> str | None:
    """Why this CPU cannot run ``coretype`` (None when it can, or when we cannot tell)."""
    return cpu_problem_for_flags(_cpu_flags(), coretype)


def cpu_problem_for_flags(flags: Iterable[str], coretype: str) -> str | None:
    """Why a CPU with ``flags`` (as /proc/cpuinfo lists them) cannot run ``coretype``."""
    needed = REQUIRED_FLAGS.get(coretype.lower())
    flags = set(flags)
    if not needed or not flags:
        return None
    missing = [flag for flag in needed if flag not in flags]
    if not missing:
        return None
    return (
        f"this CPU lacks {', '.join(missing)}, which the pinned OpenBLAS kernel {coretype} needs; "
        f"scores computed here would differ from other workers' (set {CORETYPE_SETTING} on every "
        "worker to a kernel all of them run)"
    )


def check() -> list[BlasLibrary]:
    """Refuse (:class:`BlasPinError`) unless every loaded OpenBLAS runs the pinned kernel.

    Loads numpy (and scipy's BLAS) if they are not loaded yet, so the answer is about the
    libraries scoring will use.
    """
    pinned = pinned_environment()
    if not pinned:
        return loaded_libraries()
    wanted = pinned["OPENBLAS_CORETYPE"]
    problem = cpu_problem(wanted)
    if problem:
        raise BlasPinError(problem)
    import numpy  # noqa: F401  (loads numpy's OpenBLAS)
    import scipy.linalg  # noqa: F401  (loads scipy's)

    libraries = loaded_libraries()
    wrong = [lib for lib in libraries if lib.kernel.lower() != wanted.lower()]
    if wrong:
        seen = ", ".join(f"{lib.library}: {lib.kernel}" for lib in wrong)
        raise BlasPinError(
            f"OpenBLAS runs another kernel than the pinned {wanted} ({seen}): numpy was loaded "
            "before the pin (import simulators first), or the kernel name is not the one OpenBLAS "
            "reports"
        )
    return libraries


@cache
def provenance() -> dict[str, object]:
    """What every result records about its numerics: the pin and the libraries really used."""
    libraries = check()
    return {
        "pinned": pinned_environment(),
        "blas": [asdict(lib) for lib in libraries],
        "numpy": sys.modules["numpy"].__version__,
        "scipy": sys.modules["scipy"].__version__,
        "machine": platform.machine(),
    }

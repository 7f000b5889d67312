"""Build a runner image offline: a minimal Debian rootfs plus pinned wheels, ``docker import``-ed.

No container registry is reachable from our machines, so nothing is pulled (see
``../shared/recipes/build-runner.sh`` of the project's workspace, which this follows). The steps, as root on Debian:

1. ``mmdebstrap --variant=extract`` unpacks the dependency closure of a few packages (the C/C++
   runtime, and for ``current`` Debian's python3.11; for ``r`` Debian's r-base-core,
   r-cran-jsonlite and r-cran-pbdzmq) into a directory: no maintainer scripts, ~10 s (~90 s for
   R's closure, mostly the download).
2. The interpreter: ``current`` uses Debian's; ``2021`` copies a Python 3.8 built on this Debian
   release (pyenv's, ``/root/.pyenv/versions/3.8.*``) into ``/opt/python3.8`` together with its
   ``libpython`` (so it resolves against the rootfs's bookworm libraries). ``r`` does what the
   skipped maintainer scripts would have (the BLAS/LAPACK alternatives, ``/etc/R/Renviron``),
   installs our site profile (a ``Sys.which`` that needs no shell: the image has none) and our
   ``rzmq``-compatible package (``sandbox/image/r/rzmq.R``, on pbdZMQ) with R's own installer
   functions, in a chroot, without a shell.
3. Python profiles: the host's pip installs the pinned manylinux wheels for that interpreter into
   the rootfs with ``--target --no-deps`` (the pins are the complete closure, hash-checked:
   ``sandbox/image/requirements-*.txt``, generated from the ``.in`` files by ``scripts/lock.sh``).
4. Python: ``compileall --invalidation-mode unchecked-hash`` in a chroot (a read-only root cannot
   write ``.pyc`` files later, and timestamp-based ones would be checked at every import); an
   import check (R: ``library(rzmq); library(jsonlite)``), then shells and package caches are
   removed: the image has no ``/bin/sh``.
5. ``docker import`` with uid 65534, ``HOME=/tmp`` and single-threaded BLAS/OpenMP in the
   environment. The image is tagged ``lbd-runner:<profile>`` and ``lbd-runner:<profile>-<recipe>``
   where ``<recipe>`` hashes the pins (R: the package list and our R files) and this file:
   ``if_missing`` skips the build when that tag exists (the test script's cache).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from sandbox.images import (
    IMAGE_REPOSITORY,
    PROFILES,
    R_ENVIRONMENT,
    R_EXECUTABLE,
    ProfileName,
    RunnerProfile,
)
from simulators import blas

IMAGE_DIR: Final = Path(__file__).resolve().parent
SUITE: Final = "bookworm"
MIRROR: Final = (
    "deb http://deb.debian.org/debian bookworm main\n"
    "deb http://deb.debian.org/debian bookworm-updates main\n"
    "deb http://deb.debian.org/debian-security bookworm-security main"
)
#: Debian packages of each profile's rootfs (their dependency closure is unpacked).
PACKAGES: Final[dict[ProfileName, tuple[str, ...]]] = {
    "current": ("python3", "libstdc++6", "libgcc-s1"),
    "2021": (
        "libc6",
        "libstdc++6",
        "libgcc-s1",
        "zlib1g",
        "libffi8",
        "libssl3",
        "libbz2-1.0",
        "liblzma5",
        "libsqlite3-0",
        "libuuid1",
        "libexpat1",
        "libncursesw6",
        "libreadline8",
        "libcrypt1",
        "media-types",
        "tzdata",
    ),
    # libc-bin for the C.UTF-8 locale (R warns at every start without it)
    "r": ("r-base-core", "r-cran-jsonlite", "r-cran-pbdzmq", "libc-bin"),
}
R_DIR: Final = IMAGE_DIR / "r"
#: our R files: the site profile and the rzmq package's code
R_FILES: Final = (R_DIR / "Rprofile.site.R", R_DIR / "rzmq.R")
R_SITE_LIBRARY: Final = "usr/local/lib/R/site-library"
RZMQ_DESCRIPTION: Final = """Package: rzmq
Type: Package
Title: The rzmq Interface of 2021 R Controllers, on pbdZMQ
Version: 0.9.99
Description: The functions of the CRAN package rzmq that controllers of the 2021 Learning by Doing
    competition call, implemented on Debian's pbdZMQ for lbd-eval's R runner image.
License: MIT
Imports: pbdZMQ
"""
RZMQ_EXPORTS: Final = (
    "zmq.version",
    "init.context",
    "init.socket",
    "bind.socket",
    "connect.socket",
    "disconnect.socket",
    "send.socket",
    "send.raw.string",
    "send.null.msg",
    "receive.socket",
    "receive.string",
    "receive.null.msg",
    "get.rcvmore",
)
R_SMOKE: Final = (
    "suppressPackageStartupMessages({library(rzmq); library(jsonlite)}); "
    'cat(R.version$major, ".", R.version$minor, " pbdZMQ ", format(packageVersion("pbdZMQ")), '
    '" jsonlite ", format(packageVersion("jsonlite")), " zmq ", zmq.version(), "\\n", sep = "")'
)
SITE_PACKAGES: Final[dict[ProfileName, str]] = {
    "current": "usr/local/lib/python3.11/dist-packages",
    "2021": "opt/python3.8/lib/python3.8/site-packages",
    "r": R_SITE_LIBRARY,
}
PLATFORMS: Final = (
    "manylinux_2_28_x86_64",
    "manylinux2014_x86_64",
    "manylinux2010_x86_64",
    "manylinux1_x86_64",
)
SMOKE_IMPORTS: Final = "numpy, scipy.optimize, sklearn.ensemble, zmq, joblib, onnxruntime"
#: the container environment (the runner passes the same explicitly)
IMAGE_ENV: Final[dict[str, str]] = {
    "PATH": "/usr/local/bin:/usr/bin:/bin",
    "LANG": "C.UTF-8",
    "HOME": "/tmp",
    "PYTHONUNBUFFERED": "1",
    "PYTHONDONTWRITEBYTECODE": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "ORT_DISABLE_TELEMETRY": "1",
    # the default BLAS pin (simulators.blas); the runner sets the worker's own at every launch
    **blas.pinned_environment({}),
}
SHELLS: Final = ("sh", "bash", "dash", "rbash")
#: Parts of the Python 3.8 installation a controller never needs.
_PY38_EXCLUDE: Final = (
    "lib/python3.8/test",
    "lib/python3.8/idlelib",
    "lib/python3.8/tkinter",
    "lib/python3.8/turtledemo",
    "lib/python3.8/ensurepip",
    "lib/python3.8/lib2to3/tests",
    "lib/python3.8/site-packages",
    "lib/python3.8/config-3.8-x86_64-linux-gnu",
    "lib/pkgconfig",
    "include",
    "share",
)

Log = Callable[[str], None]


class BuildError(RuntimeError):
    """A build step failed; the message says which and shows the tail of its output."""


@dataclass(frozen=True)
class BuiltImage:
    profile: ProfileName
    tag: str
    recipe_tag: str
    image_id: str  # sha256:... of the image config: the digest recorded in every ROBO result
    built: bool  # False when an image with the same recipe existed


def recipe_hash(profile: ProfileName) -> str:
    """sha256 over everything that decides the image's content: pins, packages and this recipe."""
    spec = PROFILES[profile]
    digest = hashlib.sha256()
    if spec.requirements is not None:
        digest.update((IMAGE_DIR / spec.requirements).read_bytes())
    else:
        for path in R_FILES:
            digest.update(path.read_bytes())
        digest.update(repr(sorted(spec.environment.items())).encode())
    digest.update(Path(__file__).read_bytes())
    digest.update(repr((profile, spec.python_version, PACKAGES[profile], IMAGE_ENV)).encode())
    return digest.hexdigest()


def recipe_tag(profile: ProfileName) -> str:
    return f"{PROFILES[profile].tag}-{recipe_hash(profile)[:12]}"


def find_python38() -> Path:
    """A Python 3.8 installation built on this machine (pyenv's), newest patch release first."""
    candidates = sorted(Path("/root/.pyenv/versions").glob("3.8.*"), reverse=True)
    for prefix in candidates:
        if (prefix / "bin" / "python3.8").is_file():
            return prefix
    raise BuildError(
        "no Python 3.8 found under /root/.pyenv/versions (install one with `pyenv install 3.8`)"
    )


def build_runner_image(
    profile: ProfileName,
    *,
    tag: str | None = None,
    if_missing: bool = False,
    docker: str | None = None,
    python38: Path | None = None,
    log: Log | None = None,
) -> BuiltImage:
    """Build (or, with ``if_missing``, reuse) the runner image of ``profile``; returns its id."""
    spec = PROFILES[profile]
    say = log or (lambda _msg: None)
    docker = docker or os.environ.get("DOCKER") or shutil.which("docker") or "docker"
    tag = tag or spec.tag
    rtag = recipe_tag(profile)
    if if_missing:
        existing = _image_id(docker, rtag)
        if existing:
            _run([docker, "tag", rtag, tag])
            say(f"{rtag} exists (same pins and recipe): tagged {tag}")
            return BuiltImage(profile, tag, rtag, existing, built=False)
    if os.geteuid() != 0:
        raise BuildError("building a runner image needs root (mmdebstrap, chroot)")
    if shutil.which("mmdebstrap") is None:
        raise BuildError("mmdebstrap is missing: apt-get install -y mmdebstrap")
    workroot = Path(os.environ.get("TMPDIR", "/var/tmp"))
    with tempfile.TemporaryDirectory(prefix="lbd-runner-", dir=workroot) as work:
        rootfs = Path(work) / "rootfs"
        say(f"[1/5] mmdebstrap {SUITE} ({', '.join(PACKAGES[profile])})")
        _mmdebstrap(rootfs, PACKAGES[profile])
        _write_users(rootfs)
        if profile == "2021":
            say("[2/5] copying the Python 3.8 interpreter")
            _install_python38(rootfs, python38 or find_python38())
        elif profile == "r":
            say("[2/5] R: alternatives, Renviron, site profile, the rzmq package")
            _setup_r(rootfs)
        else:
            say("[2/5] using Debian's python3.11")
        if spec.requirements is not None:
            say(f"[3/5] pip installing {spec.requirements}")
            _pip_install(rootfs, spec)
        else:
            say("[3/5] no wheels (R packages come from Debian)")
        say("[4/5] compileall, import check, removing shells")
        _finish_rootfs(rootfs, profile)
        tarball = Path(work) / "rootfs.tar"
        _run(["tar", "--numeric-owner", "-C", str(rootfs), "-cf", str(tarball), "."])
        say(f"[5/5] docker import as {rtag}")
        environment = {**IMAGE_ENV, **spec.environment}
        changes = [f"ENV {k}={v}" for k, v in environment.items()]
        command = R_EXECUTABLE if spec.runtime == "r" else "/usr/bin/python3"
        changes += ["USER 65534:65534", "WORKDIR /tmp", f'CMD ["{command}"]']
        argv = [docker, "import"]
        for change in changes:
            argv += ["--change", change]
        _run([*argv, str(tarball), rtag])
    try:
        versions = _smoke_test(docker, spec, rtag)
    except BuildError:
        subprocess.run([docker, "rmi", rtag], capture_output=True, check=False)  # not reused
        raise
    say(versions)
    _run([docker, "tag", rtag, tag])
    image_id = _image_id(docker, tag)
    if not image_id:
        raise BuildError(f"docker import reported success but {tag} does not exist")
    _drop_older_recipes(docker, profile, rtag, say)
    return BuiltImage(profile, tag, rtag, image_id, built=True)


def _smoke_test(docker: str, spec: RunnerProfile, ref: str) -> str:
    """Run the image under the sandbox's hardening and report the versions of what it holds."""
    hardened = [docker, "run", "--rm", "--network", "none", "--read-only", "--cap-drop", "ALL"]
    hardened += ["--tmpfs", "/tmp:size=16m,mode=1777", "--user", "65534:65534"]
    hardened += ["--entrypoint", spec.interpreter.program[0], ref]
    if spec.runtime == "r":
        versions = _run([*hardened, "--no-echo", "--no-restore", "-e", R_SMOKE])
        return f"smoke test (R pbdZMQ jsonlite libzmq): {versions.strip()}"
    versions = _run(
        [
            *hardened,
            "-c",
            "import sys, numpy, scipy, sklearn, zmq, joblib, onnxruntime as o; "
            "print(sys.version.split()[0], numpy.__version__, scipy.__version__, "
            "sklearn.__version__, zmq.__version__, joblib.__version__, o.__version__)",
        ]
    )
    return f"smoke test (python numpy scipy sklearn pyzmq joblib onnxruntime): {versions.strip()}"


def _drop_older_recipes(docker: str, profile: ProfileName, keep: str, say: Log) -> None:
    """Untag images of earlier recipes of this profile (their layers go when nothing uses them)."""
    listing = subprocess.run(
        [docker, "image", "ls", "--format", "{{.Repository}}:{{.Tag}}", IMAGE_REPOSITORY],
        capture_output=True,
        text=True,
        check=False,
    )
    older = [r for r in listing.stdout.split() if r.startswith(f"{IMAGE_REPOSITORY}:{profile}-")]
    for ref in older:
        if ref == keep:
            continue
        if subprocess.run([docker, "rmi", ref], capture_output=True, check=False).returncode == 0:
            say(f"removed the earlier recipe {ref}")


def _image_id(docker: str, ref: str) -> str | None:
    proc = subprocess.run(
        [docker, "image", "inspect", "--format", "{{.Id}}", ref],
        capture_output=True,
        text=True,
        check=False,
    )
    return proc.stdout.strip() or None if proc.returncode == 0 else None


def _run(argv: Sequence[str], **kwargs: object) -> str:
    proc = subprocess.run(list(argv), capture_output=True, text=True, check=False, **kwargs)  # type: ignore[call-overload]
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-25:])
        raise BuildError(
            f"{' '.join(argv[:3])} ... failed with exit code {proc.returncode}:\n{tail}"
        )
    out: str = proc.stdout
    return out


def _mmdebstrap(rootfs: Path, packages: Sequence[str]) -> None:
    excludes = ["/usr/share/man/*", "/usr/share/doc/*", "/usr/share/locale/*", "/usr/share/info/*"]
    argv = ["mmdebstrap", "--quiet", "--variant=extract", f"--include={','.join(packages)}"]
    argv += [f"--dpkgopt=path-exclude={pattern}" for pattern in excludes]
    _run([*argv, SUITE, str(rootfs), MIRROR])


def _write_users(rootfs: Path) -> None:
    (rootfs / "etc").mkdir(exist_ok=True)
    (rootfs / "etc" / "passwd").write_text(
        "root:x:0:0:root:/root:/usr/sbin/nologin\n"
        "nobody:x:65534:65534:nobody:/nonexistent:/usr/sbin/nologin\n"
    )
    (rootfs / "etc" / "group").write_text("root:x:0:\nnogroup:x:65534:\n")


def _install_python38(rootfs: Path, prefix: Path) -> None:
    target = rootfs / "opt" / "python3.8"
    excluded = {prefix / rel for rel in _PY38_EXCLUDE}

    def ignore(folder: str, names: list[str]) -> set[str]:
        return {n for n in names if Path(folder) / n in excluded or n == "__pycache__"}

    shutil.copytree(prefix, target, symlinks=True, ignore=ignore)
    (target / "lib" / "python3.8" / "site-packages").mkdir(exist_ok=True)
    libdir = rootfs / "usr" / "lib" / "x86_64-linux-gnu"  # a default search path of ld.so
    libdir.mkdir(parents=True, exist_ok=True)
    for lib in (prefix / "lib").glob("libpython3.8*.so*"):
        shutil.copy2(lib, libdir / lib.name, follow_symlinks=True)
    bindir = rootfs / "usr" / "bin"
    bindir.mkdir(parents=True, exist_ok=True)
    for name in ("python3", "python", "python3.8"):
        link = bindir / name
        if link.exists() or link.is_symlink():
            link.unlink()
        link.symlink_to("/opt/python3.8/bin/python3.8")


def _setup_r(rootfs: Path) -> None:
    """What the skipped maintainer scripts and ``R CMD INSTALL`` (a shell script) would do."""
    libdir = rootfs / "usr" / "lib" / "x86_64-linux-gnu"
    for name, sub in (("libblas.so.3", "blas"), ("liblapack.so.3", "lapack")):
        link = libdir / name
        if not (link.exists() or link.is_symlink()):
            link.symlink_to(f"{sub}/{name}")  # update-alternatives' choice: the reference BLAS
    etc = rootfs / "etc" / "R"
    shutil.copyfile(rootfs / "usr" / "lib" / "R" / "etc" / "Renviron.ucf", etc / "Renviron")
    shutil.copyfile(R_FILES[0], etc / "Rprofile.site")
    source = rootfs / "tmp" / "rzmq-source"
    (source / "R").mkdir(parents=True)
    (source / "DESCRIPTION").write_text(RZMQ_DESCRIPTION)
    (source / "NAMESPACE").write_text(f"export({', '.join(RZMQ_EXPORTS)})\n")
    shutil.copyfile(R_FILES[1], source / "R" / "rzmq.R")
    (rootfs / R_SITE_LIBRARY).mkdir(parents=True, exist_ok=True)
    _run([shutil.which("ldconfig") or "/usr/sbin/ldconfig", "-r", str(rootfs)])
    # R CMD INSTALL's steps for a package of R code only, in this R (no shell: no system())
    install = (
        'src <- "/tmp/rzmq-source"; lib <- "/'
        + R_SITE_LIBRARY
        + '"; out <- file.path(lib, "rzmq"); '
        'dir.create(file.path(out, "R"), recursive = TRUE); '
        'file.copy(file.path(src, "NAMESPACE"), out); '
        "tools:::.install_package_description(src, out); "
        "tools:::.install_package_namespace_info(out, out); "
        'file.copy(file.path(src, "R", "rzmq.R"), file.path(out, "R", "rzmq")); '
        'tools:::makeLazyLoading("rzmq", lib)'
    )
    _chroot_r(rootfs, ["-e", install])
    shutil.rmtree(source)


def _chroot_r(rootfs: Path, args: Sequence[str]) -> str:
    chroot = shutil.which("chroot") or "/usr/sbin/chroot"
    env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "LANG": "C.UTF-8", "HOME": "/tmp"}
    env.update(R_ENVIRONMENT)
    return _run([chroot, str(rootfs), R_EXECUTABLE, "--no-echo", "--no-restore", *args], env=env)


def _pip_install(rootfs: Path, spec: RunnerProfile) -> None:
    assert spec.python_version is not None
    assert spec.requirements is not None
    abi = "cp" + spec.python_version.replace(".", "")
    argv = [
        os.environ.get("LBD_HOST_PYTHON", shutil.which("python3") or "python3"),
        "-m",
        "pip",
        "install",
        "--quiet",
        "--no-compile",
        "--no-deps",
        "--require-hashes",
        "--no-warn-script-location",
        "--disable-pip-version-check",
        "--only-binary=:all:",
        "--python-version",
        spec.python_version,
        "--implementation",
        "cp",
        "--abi",
        abi,
    ]
    for platform in PLATFORMS:
        argv += ["--platform", platform]
    site = rootfs / SITE_PACKAGES[spec.name]
    site.mkdir(parents=True, exist_ok=True)
    _run([*argv, "--target", str(site), "-r", str(IMAGE_DIR / spec.requirements)])
    shutil.rmtree(site / "bin", ignore_errors=True)


def _finish_rootfs(rootfs: Path, profile: ProfileName) -> None:
    _run([shutil.which("ldconfig") or "/usr/sbin/ldconfig", "-r", str(rootfs)])
    if profile == "r":
        _chroot_r(rootfs, ["-e", R_SMOKE])
    else:
        _compile_python(rootfs, profile)
    for bindir in ("bin", "usr/bin", "sbin", "usr/sbin"):
        for shell in SHELLS:
            path = rootfs / bindir / shell
            if path.is_symlink() or path.exists():
                path.unlink()
    for rel in ("var/lib/apt/lists", "var/cache/apt", "var/log", "tmp"):
        folder = rootfs / rel
        if folder.is_dir() and not folder.is_symlink():
            for child in folder.iterdir():
                if child.is_dir() and not child.is_symlink():
                    shutil.rmtree(child)
                else:
                    child.unlink()
    (rootfs / "tmp").mkdir(exist_ok=True)
    (rootfs / "tmp").chmod(0o1777)


def _compile_python(rootfs: Path, profile: ProfileName) -> None:
    chroot = shutil.which("chroot") or "/usr/sbin/chroot"
    stdlib = "/usr/lib/python3.11" if profile == "current" else "/opt/python3.8/lib/python3.8"
    site = "/" + SITE_PACKAGES[profile]
    _run(
        [
            chroot,
            str(rootfs),
            "/usr/bin/python3",
            "-m",
            "compileall",
            "-q",
            "--invalidation-mode",
            "unchecked-hash",
            stdlib,
            site,
        ],
        env={"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8"},
    )
    _run(
        [chroot, str(rootfs), "/usr/bin/python3", "-c", f"import {SMOKE_IMPORTS}"],
        env={"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8", "OMP_NUM_THREADS": "1"},
    )

"""``lbd runner import IMAGE.tar --name NAME``: an organizer-vetted image built elsewhere.

For runtimes no image can be built for offline here (Julia is not in Debian 12), or an image a
2021 participant named that the organizer chose to trust, the organizer brings a ``docker save``
tar. Importing it:

1. ``docker load``s the tar (one image, or the one ``--image`` names);
2. flattens it: its filesystem (``docker create`` + ``docker export``, nothing runs) is imported
   again as ``lbd-imported:NAME`` with *our* configuration only -- uid 65534, ``WORKDIR /tmp``,
   our environment plus the organizer's ``--env`` additions -- so the image's own ENTRYPOINT, CMD,
   USER, ENV, volumes, health check and labels are gone, not merely overridden (Docker would
   merge an image's ENV into any container's). The runner adds the rest of the hardening at
   every start: read-only root, no network, our limits, no capabilities, and our entry: the
   interpreter ``start.sh`` names, run on the submission's script;
3. checks that the runtime's interpreter starts under that hardening;
4. records the image's digest in the organizer's allowlist file (``imported``), with the
   ``metadata`` names (``--accepts``) that run on it; the runner refuses to start a container
   from ``lbd-imported:NAME`` once its id differs from the recorded digest.

Tags the load created (the source image's own names) are removed again; only the flattened image
stays. Every worker that runs such submissions needs the same import (same file, same digest).
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from sandbox.image.build import IMAGE_ENV, BuildError
from sandbox.images import (
    IMPORT_NAME,
    PROFILE_NAMES,
    RUNTIMES,
    ImageAllowlist,
    ImportedImage,
)
from sandbox.runners.seccomp import profile_text

__all__ = ["import_image"]

Log = Callable[[str], None]
#: the container environment recorded in a flattened image (the runner sets it again at start)
_SMOKE: Final[Mapping[str, tuple[str, ...]]] = {
    "python": (
        "-c",
        "import json, sys, zmq; print('python', sys.version.split()[0], 'pyzmq', zmq.__version__)",
    ),
    "r": ("-e", "cat('R', R.version$major, R.version$minor, '\\n')"),
    "julia": ("--version",),
}


@dataclass(frozen=True)
class ImportResult:
    image: ImportedImage
    source: str
    allowlist: Path
    accepts: tuple[str, ...]


def import_image(
    tarball: Path,
    name: str,
    *,
    allowlist: Path,
    runtime: str = "python",
    environment: Mapping[str, str] | None = None,
    accepts: Sequence[str] = (),
    source: str | None = None,
    docker: str | None = None,
    log: Log | None = None,
) -> ImportResult:
    """Load, flatten, check and record ``tarball`` as the imported profile ``name``."""
    say = log or (lambda _msg: None)
    docker = docker or os.environ.get("DOCKER") or shutil.which("docker") or "docker"
    if not IMPORT_NAME.match(name) or name in PROFILE_NAMES:
        raise BuildError(
            f"--name {name!r}: use lower-case letters, digits, '.', '_' or '-' (at most 64), "
            f"and none of the built profiles {', '.join(PROFILE_NAMES)}"
        )
    if runtime not in RUNTIMES:
        raise BuildError(f"--runtime {runtime!r}: one of {', '.join(sorted(RUNTIMES))}")
    current = ImageAllowlist.from_file(allowlist) if allowlist.exists() else ImageAllowlist()
    env = {**IMAGE_ENV, **(environment or {})}
    before = _tags(docker)
    say(f"[1/4] docker load -i {tarball}")
    loaded = _load(docker, tarball)
    try:
        chosen = _choose(loaded, source)
        tag = ImportedImage(name, "sha256:", runtime).tag
        say(f"[2/4] flattening {chosen} into {tag} (its ENTRYPOINT, CMD, USER and ENV dropped)")
        _flatten(docker, chosen, tag, env)
    finally:
        for ref in loaded:
            if ref not in before and ":" in ref and not ref.startswith("sha256:"):
                subprocess.run([docker, "rmi", ref], capture_output=True, check=False)
    say(f"[3/4] checking that {RUNTIMES[runtime].label} starts under the sandbox's hardening")
    try:
        version = _smoke(docker, tag, runtime, env)
    except BuildError:
        subprocess.run([docker, "rmi", tag], capture_output=True, check=False)
        raise
    say(f"      {version}")
    digest = _image_id(docker, tag)
    image = ImportedImage(
        name,
        digest,
        runtime,
        dict(environment or {}),
        source=f"{tarball.name}: {chosen}",
        imported_at=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    )
    say(f"[4/4] recording {digest} in {allowlist}")
    _write_json(allowlist, current.with_import(image, accepts).to_json())
    return ImportResult(image, chosen, allowlist, tuple(accepts))


def _run(argv: Sequence[str], **kwargs: object) -> str:
    proc = subprocess.run(list(argv), capture_output=True, text=True, check=False, **kwargs)  # type: ignore[call-overload]
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-15:])
        raise BuildError(
            f"{' '.join(argv[:3])} ... failed with exit code {proc.returncode}:\n{tail}"
        )
    out: str = proc.stdout
    return out


def _tags(docker: str) -> set[str]:
    listing = _run([docker, "image", "ls", "--format", "{{.Repository}}:{{.Tag}}"])
    return set(listing.split())


def _load(docker: str, tarball: Path) -> list[str]:
    out = _run([docker, "load", "-i", str(tarball)])
    refs = []
    for line in out.splitlines():
        for prefix in ("Loaded image: ", "Loaded image ID: "):
            if line.startswith(prefix):
                refs.append(line[len(prefix) :].strip())
    if not refs:
        raise BuildError(f"docker load of {tarball} reported no image:\n{out[-2000:]}")
    return refs


def _choose(loaded: Sequence[str], source: str | None) -> str:
    if source is not None:
        if source not in loaded:
            raise BuildError(
                f"--image {source!r} is not in the tar (it holds: {', '.join(loaded)})"
            )
        return source
    if len(loaded) != 1:
        raise BuildError(
            f"the tar holds several images ({', '.join(loaded)}): pick one with --image"
        )
    return loaded[0]


def _flatten(docker: str, ref: str, tag: str, env: Mapping[str, str]) -> None:
    container = _run([docker, "create", "--entrypoint", "/lbd-never-run", ref]).strip()
    try:
        changes = [f"ENV {k}={v}" for k, v in env.items()]
        changes += ["USER 65534:65534", "WORKDIR /tmp"]
        importer = [docker, "import"]
        for change in changes:
            importer += ["--change", change]
        with tempfile.TemporaryFile() as errors:
            export = subprocess.Popen(
                [docker, "export", container], stdout=subprocess.PIPE, stderr=errors
            )
            assert export.stdout is not None
            imported = subprocess.run(
                [*importer, "-", tag],
                stdin=export.stdout,
                capture_output=True,
                text=True,
                check=False,
            )
            export.stdout.close()
            export.wait()
            if export.returncode != 0 or imported.returncode != 0:
                errors.seek(0)
                detail = errors.read().decode(errors="replace") + imported.stderr
                raise BuildError(f"flattening {ref} failed:\n{detail[-2000:]}")
    finally:
        subprocess.run([docker, "rm", "-f", container], capture_output=True, check=False)


def _smoke(docker: str, tag: str, runtime: str, env: Mapping[str, str]) -> str:
    program = RUNTIMES[runtime].imported.program
    with tempfile.NamedTemporaryFile("w", prefix="lbd-seccomp-", suffix=".json") as profile:
        profile.write(profile_text())  # the controllers' seccomp profile, as the runner gives it
        profile.flush()
        argv = [docker, "run", "--rm", "--network", "none", "--read-only", "--cap-drop", "ALL"]
        argv += ["--security-opt", "no-new-privileges", "--security-opt", f"seccomp={profile.name}"]
        argv += ["--user", "65534:65534", "--tmpfs", "/tmp:size=16m,mode=1777", "--workdir", "/tmp"]
        for key, value in env.items():
            argv += ["--env", f"{key}={value}"]
        argv += ["--entrypoint", program[0], tag, *program[1:], *_SMOKE[runtime]]
        return _run(argv).strip() or "(no output)"


def _image_id(docker: str, ref: str) -> str:
    return _run([docker, "image", "inspect", "--format", "{{.Id}}", ref]).strip()


def _write_json(path: Path, content: object) -> None:
    """Replace ``path`` atomically (a worker reading it at start never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        json.dump(content, fh, indent=1, sort_keys=True)
        fh.write("\n")
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)

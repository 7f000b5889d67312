"""Runner images: the profiles we build, and the organizer's allowlist of ``metadata`` image names.

A 2021 submission names a Docker image in its ``metadata`` file (first token). No registry is
reachable and arbitrary images are not trusted, so the name only *selects* one of our own offline
built runner images through an allowlist that the organizer controls: a name matches a pattern
(``fnmatch``, after normalising ``docker.io/library/`` prefixes and a missing tag to ``latest``)
and maps to a profile. An unknown name is an ``invalid_submission`` at upload.

Profiles: ``current`` (Python 3.11 with today's pinned libraries) and ``2021`` (Python 3.8 with the
library versions of the 2021 competition image, for controllers that pickled models newer
scikit-learn cannot load). When the ``2021`` image is not built on a worker, the evaluation falls
back to ``current`` and says so in its warnings.
"""

from __future__ import annotations

import fnmatch
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal

from simulators.errors import Location, SubmissionError

ProfileName = Literal["current", "2021"]
PROFILE_NAMES: Final[tuple[ProfileName, ...]] = ("current", "2021")
IMAGE_REPOSITORY: Final = "lbd-runner"


@dataclass(frozen=True)
class RunnerProfile:
    """One runner image we know how to build: its tag, interpreter and pinned requirements."""

    name: ProfileName
    python_version: str  # major.minor
    requirements: str  # file name under sandbox/image/

    @property
    def tag(self) -> str:
        return f"{IMAGE_REPOSITORY}:{self.name}"


PROFILES: Final[Mapping[ProfileName, RunnerProfile]] = {
    "current": RunnerProfile("current", "3.11", "requirements-current.txt"),
    "2021": RunnerProfile("2021", "3.8", "requirements-2021.txt"),
}

#: Default organizer allowlist: pattern -> profile. Our own tags, and Python base images by the
#: interpreter generation they imply (3.6-3.9 were the 2021 competition's era).
DEFAULT_ALLOWLIST: Final[Mapping[str, ProfileName]] = {
    f"{IMAGE_REPOSITORY}:current": "current",
    f"{IMAGE_REPOSITORY}:latest": "current",
    f"{IMAGE_REPOSITORY}:2021": "2021",
    "python:3.6*": "2021",
    "python:3.7*": "2021",
    "python:3.8*": "2021",
    "python:3.9*": "2021",
    "python:3.1[0-9]*": "current",
    "python:latest": "current",
}


def normalise_image_name(name: str) -> str:
    """``docker.io/library/python`` -> ``python:latest``; lower case; digests kept.

    Applied to allowlist patterns too, except that a pattern ending in a wildcard gets no tag.
    """
    name = name.strip().lower()
    for prefix in ("docker.io/", "index.docker.io/", "registry-1.docker.io/"):
        if name.startswith(prefix):
            name = name[len(prefix) :]
    name = name.removeprefix("library/")
    last = name.rsplit("/", 1)[-1]
    if "@" not in last and ":" not in last and not last.endswith(("*", "?", "]")):
        name += ":latest"
    return name


@dataclass(frozen=True)
class ImageAllowlist:
    """Organizer-controlled mapping of submission image names to runner profiles."""

    entries: tuple[tuple[str, ProfileName], ...]
    default_profile: ProfileName = "current"

    @classmethod
    def default(cls) -> ImageAllowlist:
        return cls.from_mapping(DEFAULT_ALLOWLIST)

    @classmethod
    def from_mapping(
        cls, mapping: Mapping[str, str], default_profile: str = "current"
    ) -> ImageAllowlist:
        entries = []
        for pattern, profile in mapping.items():
            entries.append((normalise_image_name(pattern), _check_profile(profile, pattern)))
        return cls(tuple(entries), _check_profile(default_profile, "default_profile"))

    @classmethod
    def from_file(cls, path: Path) -> ImageAllowlist:
        """A JSON file ``{"images": {pattern: profile}, "default_profile": "current"}``."""
        raw = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(raw, dict) or not isinstance(raw.get("images"), dict):
            raise ValueError(f"{path}: expected an object with an 'images' mapping")
        return cls.from_mapping(raw["images"], str(raw.get("default_profile", "current")))

    def patterns(self) -> Iterable[str]:
        return (pattern for pattern, _ in self.entries)

    def resolve(self, image_name: str | None, *, file: str = "metadata") -> ProfileName:
        """The profile for ``image_name``; no name (no ``metadata``) gets the default profile."""
        if image_name is None or not image_name.strip():
            return self.default_profile
        normal = normalise_image_name(image_name)
        for pattern, profile in self.entries:
            if fnmatch.fnmatchcase(normal, pattern):
                return profile
        raise SubmissionError(
            "unknown_image",
            f"the image {image_name!r} named in {file} is not on this competition's allowlist "
            f"(allowed: {', '.join(sorted(self.patterns()))})",
            Location(file=file),
        )


def _check_profile(profile: str, where: str) -> ProfileName:
    for name in PROFILE_NAMES:
        if profile == name:
            return name
    raise ValueError(f"{where}: unknown runner profile {profile!r} (known: {PROFILE_NAMES})")

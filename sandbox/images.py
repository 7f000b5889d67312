"""Runner images: the profiles we build or import, and which one a submission's ``metadata`` gets.

A 2021 submission names a Docker image in its ``metadata`` file (first token). No registry is
reachable and arbitrary images are not trusted, so the name only *selects* a runner profile:

* **Built** profiles (``lbd runner build``, offline, from Debian packages and pinned wheels):
  ``current`` (Python 3.11 with today's pinned libraries), ``2021`` (Python 3.8 with the library
  versions of the 2021 competition image) and ``r`` (Debian's R with jsonlite, pbdZMQ and our
  ``rzmq``-compatible package, for unchanged 2021 R controllers).
* **Imported** profiles (``lbd runner import IMAGE.tar --name NAME``): an organizer-vetted image
  built elsewhere, for runtimes that cannot be built offline here (Julia is not in Debian 12).
  Its digest is recorded in the organizer's allowlist file; it runs under exactly our hardening.

Which name gets which profile is an :class:`ImagePolicy`, combined from (first match wins) the
organizer's allowlist file (:class:`ImageAllowlist`), the competition bundle's
``robo/images.json`` (:class:`simulators.image_policy.CompetitionImages`) and our built-in names
(our own tags, Python and R base images by the interpreter they imply). A name none of them lists
runs on the policy's profile with a visible warning ("image X is not available here; ran on
lbd-runner:2021"), or is refused, as the competition (or the organizer) says. A ``metadata`` name
that is not a valid image reference, or is longer than 255 characters, is refused; every image
error lists the names the competition accepts.

The runtime a submission needs comes from its ``start.sh`` (``python``, ``Rscript``, ``julia``):
a name that maps to a profile of another runtime is refused, except that an unknown name runs on
a profile of the right runtime. When the ``2021`` image is not built on a worker, the evaluation
falls back to ``current`` and says so in its warnings.
"""

from __future__ import annotations

import fnmatch
import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

from simulators.errors import Location, SubmissionError
from simulators.image_policy import UNKNOWN_ACTIONS, CompetitionImages, UnknownAction

__all__ = [
    "IMAGE_REPOSITORY",
    "IMPORT_NAME",
    "PROFILES",
    "PROFILE_NAMES",
    "PYTHON_INTERPRETER",
    "RUNTIMES",
    "R_ENVIRONMENT",
    "R_EXECUTABLE",
    "ImageAllowlist",
    "ImagePolicy",
    "ImportedImage",
    "Interpreter",
    "Launch",
    "ProfileName",
    "RunnerProfile",
    "UnknownImages",
]

ProfileName = Literal["current", "2021", "r"]
PROFILE_NAMES: Final[tuple[ProfileName, ...]] = ("current", "2021", "r")
IMAGE_REPOSITORY: Final = "lbd-runner"
IMPORTED_REPOSITORY: Final = "lbd-imported"
#: the longest ``metadata`` image name accepted (Docker's limit on a repository name)
MAX_IMAGE_NAME: Final = 255
#: what ``lbd runner import --name`` accepts (a Docker tag that cannot be mistaken for a built one)
IMPORT_NAME: Final = re.compile(r"^[a-z0-9][a-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class Interpreter:
    """How a runtime runs one script: ``program...``, the script (formatted), then its arguments."""

    runtime: str
    program: tuple[str, ...]
    script_format: str = "{script}"
    #: put before the script's own arguments, when it has any (R's ``--args``)
    args_prefix: tuple[str, ...] = ()

    def argv(self, script: str, args: Sequence[str] = ()) -> list[str]:
        extra = [*self.args_prefix, *args] if args else []
        return [*self.program, self.script_format.format(script=script), *extra]


@dataclass(frozen=True)
class Runtime:
    """A language a controller can be written in, as ``start.sh`` names its interpreter."""

    name: str
    label: str
    #: how an imported image runs it (found on our PATH, with the import's environment)
    imported: Interpreter
    #: why no image of it can be built here; None: a built profile provides it
    not_buildable: str | None = None


RUNTIMES: Final[Mapping[str, Runtime]] = {
    "python": Runtime("python", "Python", Interpreter("python", ("python3", "-u"))),
    "r": Runtime("r", "R", Interpreter("r", ("Rscript",))),
    "julia": Runtime(
        "julia",
        "Julia",
        Interpreter("julia", ("julia",)),
        not_buildable="Julia is not packaged in Debian 12, so no image of it can be built offline "
        "here",
    ),
}

PYTHON_INTERPRETER: Final = Interpreter("python", ("/usr/bin/python3", "-u"))
#: R without its shell front end (the runner images have no shell): what ``Rscript x.R a`` runs
R_EXECUTABLE: Final = "/usr/lib/R/bin/exec/R"
R_INTERPRETER: Final = Interpreter(
    "r", (R_EXECUTABLE, "--no-echo", "--no-restore"), "--file={script}", ("--args",)
)
#: what R's shell front end would have exported (R_HOME/etc/Renviron sets the rest)
R_ENVIRONMENT: Final[Mapping[str, str]] = {
    "R_HOME": "/usr/lib/R",
    "R_SHARE_DIR": "/usr/share/R/share",
    "R_INCLUDE_DIR": "/usr/share/R/include",
    "R_DOC_DIR": "/usr/share/R/doc",
    "R_ARCH": "",
    "R_LIBS_USER": "/nonexistent",
}


@dataclass(frozen=True)
class RunnerProfile:
    """One runner image we know how to build: its tag, runtime, interpreter and pins."""

    name: ProfileName
    runtime: str
    description: str
    interpreter: Interpreter
    #: Python profiles: major.minor and the pinned requirements (a file under sandbox/image/)
    python_version: str | None = None
    requirements: str | None = None
    #: added to the container environment (the runner's own, never the image's)
    environment: Mapping[str, str] = field(default_factory=dict)

    @property
    def tag(self) -> str:
        return f"{IMAGE_REPOSITORY}:{self.name}"


PROFILES: Final[Mapping[ProfileName, RunnerProfile]] = {
    "current": RunnerProfile(
        "current",
        "python",
        "Python 3.11 with today's pinned libraries",
        PYTHON_INTERPRETER,
        "3.11",
        "requirements-current.txt",
    ),
    "2021": RunnerProfile(
        "2021",
        "python",
        "Python 3.8 with the library versions of the 2021 competition image",
        PYTHON_INTERPRETER,
        "3.8",
        "requirements-2021.txt",
    ),
    "r": RunnerProfile(
        "r",
        "r",
        "Debian's R 4.2 with jsonlite, pbdZMQ and an rzmq-compatible package",
        R_INTERPRETER,
        environment=R_ENVIRONMENT,
    ),
}

#: Names every competition accepts: our own tags, and base images by the interpreter they imply
#: (Python 3.6-3.9 were the 2021 competition's era).
BUILTIN_IMAGES: Final[Mapping[str, str]] = {
    f"{IMAGE_REPOSITORY}:current": "current",
    f"{IMAGE_REPOSITORY}:latest": "current",
    f"{IMAGE_REPOSITORY}:2021": "2021",
    f"{IMAGE_REPOSITORY}:r": "r",
    "python:3.6*": "2021",
    "python:3.7*": "2021",
    "python:3.8*": "2021",
    "python:3.9*": "2021",
    "python:3.1[0-9]*": "current",
    "python:latest": "current",
    "r-base:*": "r",
    "rocker/r-ver:*": "r",
}
#: kept for callers of the earlier module: the built-in names
DEFAULT_ALLOWLIST: Final = BUILTIN_IMAGES

# Docker's reference grammar (distribution/reference): [domain/]path[:tag][@digest]
_DOMAIN_PART = r"(?:[a-zA-Z0-9]|[a-zA-Z0-9][a-zA-Z0-9-]*[a-zA-Z0-9])"
_DOMAIN = rf"(?:{_DOMAIN_PART}(?:\.{_DOMAIN_PART})*(?::[0-9]+)?)"
_PATH_PART = r"(?:[a-z0-9]+(?:(?:[._]|__|-+)[a-z0-9]+)*)"
_TAG = r"(?:[\w][\w.-]{0,127})"
_DIGEST = r"(?:[A-Za-z][A-Za-z0-9]*(?:[-_+.][A-Za-z][A-Za-z0-9]*)*:[0-9a-fA-F]{32,})"
_REFERENCE: Final = re.compile(
    rf"^(?:{_DOMAIN}/)?{_PATH_PART}(?:/{_PATH_PART})*(?::{_TAG})?(?:@{_DIGEST})?$"
)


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


def reference_problem(name: str) -> str | None:
    """Why ``name`` is not a Docker image reference we accept, or None when it is one."""
    if len(name) > MAX_IMAGE_NAME:
        return f"it has {len(name)} characters; at most {MAX_IMAGE_NAME} are accepted"
    if not _REFERENCE.match(name):
        return (
            "it is not a Docker image reference ([registry/]name[:tag][@digest], the name in "
            "lower case)"
        )
    return None


# --------------------------------------------------------------------------------------------
# Imported images and the organizer's allowlist file


@dataclass(frozen=True)
class ImportedImage:
    """An organizer-vetted image loaded by ``lbd runner import``; runs only under our hardening."""

    name: str
    digest: str  # sha256:... of the image we made (the flattened filesystem and our config)
    runtime: str
    #: the organizer's additions to the container environment (the image's own ENV is dropped)
    environment: Mapping[str, str] = field(default_factory=dict)
    source: str = ""  # the tar file and the image it held
    imported_at: str = ""

    @property
    def tag(self) -> str:
        return f"{IMPORTED_REPOSITORY}:{self.name}"

    @property
    def interpreter(self) -> Interpreter:
        return RUNTIMES[self.runtime].imported

    def as_dict(self) -> dict[str, Any]:
        return {
            "digest": self.digest,
            "runtime": self.runtime,
            "environment": dict(self.environment),
            "source": self.source,
            "imported_at": self.imported_at,
        }

    @classmethod
    def from_dict(cls, name: str, raw: Any) -> ImportedImage:
        if not IMPORT_NAME.match(name) or name in PROFILE_NAMES:
            raise ValueError(f"imported image name {name!r} is not a valid import name")
        if not isinstance(raw, dict):
            raise ValueError(f"imported image {name!r}: expected an object")
        digest, runtime = raw.get("digest"), raw.get("runtime", "python")
        if not isinstance(digest, str) or not digest.startswith("sha256:"):
            raise ValueError(f"imported image {name!r}: 'digest' must be sha256:...")
        if runtime not in RUNTIMES:
            raise ValueError(
                f"imported image {name!r}: unknown runtime {runtime!r} (known: {sorted(RUNTIMES)})"
            )
        env = raw.get("environment", {})
        if not isinstance(env, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in env.items()
        ):
            raise ValueError(f"imported image {name!r}: 'environment' must map names to strings")
        return cls(
            name,
            digest,
            runtime,
            dict(env),
            str(raw.get("source", "")),
            str(raw.get("imported_at", "")),
        )


@dataclass(frozen=True)
class UnknownImages:
    """What a name no list matches gets: ``run`` on ``profile`` with a warning, or ``refuse``."""

    action: UnknownAction
    profile: str | None = None


#: the keys of an organizer's allowlist file
ALLOWLIST_KEYS: Final = frozenset({"images", "default_profile", "unknown_images", "imported"})


@dataclass(frozen=True)
class ImageAllowlist:
    """The organizer's file (``LBD_RUNNER_ALLOWLIST``): adds names to the competition's policy,
    may override what unknown names and uploads without a name get, and records imported images.

    ``{"images": {pattern: profile}, "default_profile": "current",
    "unknown_images": {"action": "run", "profile": "2021"},
    "imported": {name: {"digest": "sha256:...", "runtime": "python", ...}}}``; every key optional.
    """

    entries: tuple[tuple[str, str], ...] = ()
    default_profile: str | None = None
    unknown: UnknownImages | None = None
    imported: Mapping[str, ImportedImage] = field(default_factory=dict)

    @classmethod
    def default(cls) -> ImageAllowlist:
        """No organizer file: the competition's policy alone."""
        return cls()

    @classmethod
    def from_mapping(
        cls,
        mapping: Mapping[str, str],
        default_profile: str | None = None,
        *,
        unknown: UnknownImages | None = None,
        imported: Mapping[str, ImportedImage] | None = None,
    ) -> ImageAllowlist:
        imported = dict(imported or {})
        known = {*PROFILE_NAMES, *imported}
        entries = tuple(
            (pattern, _check_profile(profile, pattern, known))
            for pattern, profile in mapping.items()
        )
        if default_profile is not None:
            _check_profile(default_profile, "default_profile", known)
        if unknown is not None and unknown.profile is not None:
            _check_profile(unknown.profile, "unknown_images", known)
        return cls(entries, default_profile, unknown, imported)

    @classmethod
    def from_file(cls, path: Path) -> ImageAllowlist:
        raw = json.loads(path.read_text(encoding="utf-8"))
        return cls.from_json(raw, where=str(path))

    @classmethod
    def from_json(cls, raw: Any, *, where: str = "allowlist") -> ImageAllowlist:
        if not isinstance(raw, dict):
            raise ValueError(f"{where}: expected a JSON object")
        images = raw.get("images", {})
        if not isinstance(images, dict):
            raise ValueError(f"{where}: 'images' must map image names to runner profiles")
        imported_raw = raw.get("imported", {})
        if not isinstance(imported_raw, dict):
            raise ValueError(f"{where}: 'imported' must map names to imported images")
        imported = {name: ImportedImage.from_dict(name, v) for name, v in imported_raw.items()}
        unknown = None
        if "unknown_images" in raw:
            spec = raw["unknown_images"]
            if not isinstance(spec, dict) or spec.get("action") not in UNKNOWN_ACTIONS:
                raise ValueError(
                    f"{where}: 'unknown_images' must be an object whose 'action' is one of "
                    f"{UNKNOWN_ACTIONS}"
                )
            profile = spec.get("profile")
            if spec["action"] == "run" and not isinstance(profile, str):
                raise ValueError(f"{where}: 'unknown_images' that run must name a 'profile'")
            unknown = UnknownImages(spec["action"], profile if spec["action"] == "run" else None)
        default = raw.get("default_profile")
        return cls.from_mapping(
            {str(k): str(v) for k, v in images.items()},
            None if default is None else str(default),
            unknown=unknown,
            imported=imported,
        )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"images": dict(self.entries)}
        if self.default_profile is not None:
            out["default_profile"] = self.default_profile
        if self.unknown is not None:
            out["unknown_images"] = {"action": self.unknown.action}
            if self.unknown.profile is not None:
                out["unknown_images"]["profile"] = self.unknown.profile
        if self.imported:
            out["imported"] = {name: image.as_dict() for name, image in self.imported.items()}
        return out

    def with_import(self, image: ImportedImage, accepts: Sequence[str] = ()) -> ImageAllowlist:
        """This list with ``image`` recorded (replacing one of that name) and names mapped to it."""
        imported = {**self.imported, image.name: image}
        entries = [(p, prof) for p, prof in self.entries if p not in accepts]
        entries += [(pattern, image.name) for pattern in accepts]
        return ImageAllowlist(tuple(entries), self.default_profile, self.unknown, imported)


def _check_profile(profile: str, where: str, known: Iterable[str]) -> str:
    names = sorted(known)
    if profile not in names:
        raise ValueError(f"{where}: unknown runner profile {profile!r} (known: {names})")
    return profile


# --------------------------------------------------------------------------------------------
# The combined policy


@dataclass(frozen=True)
class Resolution:
    """The profile a submission runs on, and what the participant is told about the choice."""

    profile: str
    runtime: str
    warning: str | None = None


@dataclass(frozen=True)
class Launch:
    """What a runner needs to start a controller of one profile."""

    profile: str
    tag: str
    runtime: str
    interpreter: Interpreter
    environment: Mapping[str, str]
    #: an imported image must still be the one the organizer vetted
    digest: str | None = None


@dataclass(frozen=True)
class _Entry:
    written: str  # as the organizer or the bundle wrote it (for messages)
    pattern: str  # normalised
    profile: str


@dataclass(frozen=True)
class ImagePolicy:
    """Which runner profile a ``metadata`` image name gets (see the module docstring)."""

    entries: tuple[_Entry, ...]
    default_profile: str
    unknown: UnknownImages
    imported: Mapping[str, ImportedImage] = field(default_factory=dict)

    @classmethod
    def combine(
        cls, competition: CompetitionImages | None, organizer: ImageAllowlist | None = None
    ) -> ImagePolicy:
        """The organizer's entries first, then the competition's, then our built-in names."""
        organizer = organizer or ImageAllowlist.default()
        imported = dict(organizer.imported)
        entries = [_Entry(p, normalise_image_name(p), prof) for p, prof in organizer.entries]
        if competition is not None:
            entries += [_Entry(p, normalise_image_name(p), prof) for p, prof in competition.images]
        entries += [_Entry(p, normalise_image_name(p), prof) for p, prof in BUILTIN_IMAGES.items()]
        entries += [_Entry(image.tag, image.tag, name) for name, image in imported.items()]
        default = organizer.default_profile or (
            competition.default_profile if competition is not None else None
        )
        unknown = organizer.unknown
        if unknown is None and competition is not None:
            unknown = UnknownImages(competition.unknown_action, competition.unknown_profile)
        policy = cls(
            tuple(entries), default or "current", unknown or UnknownImages("refuse"), imported
        )
        for name in (policy.default_profile, policy.unknown.profile):
            if name is not None and not policy.available(name):
                raise ValueError(f"the image policy names a runner profile it lacks: {name!r}")
        return policy

    @classmethod
    def default(cls) -> ImagePolicy:
        """No competition policy and no organizer file: built-in names; unknown ones refused."""
        return cls.combine(None, None)

    # ---------------------------------------------------------------------------- profiles

    def available(self, profile: str) -> bool:
        return profile in PROFILES or profile in self.imported

    def runtime_of(self, profile: str) -> str | None:
        if profile in PROFILES:
            return PROFILES[profile].runtime  # type: ignore[index]
        if profile in self.imported:
            return self.imported[profile].runtime
        return None

    def launch(self, profile: str) -> Launch:
        """How to run ``profile`` (a built or imported one; KeyError otherwise)."""
        if profile in PROFILES:
            built = PROFILES[profile]  # type: ignore[index]
            return Launch(
                profile, built.tag, built.runtime, built.interpreter, dict(built.environment)
            )
        image = self.imported[profile]
        return Launch(
            profile,
            image.tag,
            image.runtime,
            image.interpreter,
            dict(image.environment),
            image.digest,
        )

    def tag_of(self, profile: str) -> str:
        return self.launch(profile).tag if self.available(profile) else profile

    def accepted(self) -> list[str]:
        """The names this competition accepts (as written), for messages."""
        seen: dict[str, None] = {}
        for entry in self.entries:
            seen.setdefault(entry.written, None)
        return list(seen)

    def describe_accepted(self) -> str:
        text = "accepted: " + ", ".join(self.accepted())
        if self.unknown.action == "run" and self.unknown.profile is not None:
            text += f"; any other valid name runs on {self.tag_of(self.unknown.profile)}"
        return text

    # ---------------------------------------------------------------------------- resolving

    def resolve(
        self, image_name: str | None, runtime: str = "python", *, file: str = "metadata"
    ) -> Resolution:
        """The profile for ``image_name`` and a submission whose ``start.sh`` runs ``runtime``."""
        where = Location(file=file)
        if image_name is None or not image_name.strip():
            return self._for_runtime(self.default_profile, runtime, None, where, explicit=False)
        problem = reference_problem(image_name)
        if problem is not None:
            raise SubmissionError(
                "bad_image_name",
                f"the image name {image_name[:80]!r} in {file} is refused: {problem} "
                f"({self.describe_accepted()})",
                where,
                accepted=self.accepted(),
            )
        normal = normalise_image_name(image_name)
        for entry in self.entries:
            if fnmatch.fnmatchcase(normal, entry.pattern):
                return self._for_runtime(entry.profile, runtime, image_name, where, explicit=True)
        if self.unknown.action == "refuse" or self.unknown.profile is None:
            raise SubmissionError(
                "unknown_image",
                f"the image {image_name!r} named in {file} is not on this competition's "
                f"allowlist ({self.describe_accepted()})",
                where,
                accepted=self.accepted(),
            )
        return self._for_runtime(self.unknown.profile, runtime, image_name, where, explicit=False)

    def _for_runtime(
        self, profile: str, runtime: str, image_name: str | None, where: Location, *, explicit: bool
    ) -> Resolution:
        named = f"the image {image_name!r} named in {where.file}" if image_name else "this upload"
        if not self.available(profile):
            raise self._unavailable(profile, named, where)
        have = self.runtime_of(profile)
        if have != runtime:
            if explicit:
                raise SubmissionError(
                    "runtime_mismatch",
                    f"{named} runs {_label(have)} controllers ({self.tag_of(profile)}), but "
                    f"start.sh runs {_label(runtime)} ({self.describe_accepted()})",
                    where,
                    accepted=self.accepted(),
                )
            profile = self._profile_for(runtime, named, where)
        if explicit:
            return Resolution(profile, runtime)
        if image_name is None:
            warning = None if profile == self.default_profile else f"ran on {self.tag_of(profile)}"
            return Resolution(profile, runtime, warning)
        return Resolution(
            profile,
            runtime,
            f"image {image_name} is not available here; ran on {self.tag_of(profile)}",
        )

    def _profile_for(self, runtime: str, named: str, where: Location) -> str:
        if self.unknown.profile is not None and self.runtime_of(self.unknown.profile) == runtime:
            return self.unknown.profile
        for built in PROFILES.values():
            if built.runtime == runtime:
                return built.name
        for image in self.imported.values():
            if image.runtime == runtime:
                return image.name
        raise self._unavailable(runtime, named, where)

    def _unavailable(self, profile: str, named: str, where: Location) -> SubmissionError:
        known = RUNTIMES.get(profile)
        if known is not None and known.not_buildable:
            why = (
                f"the {known.label} runtime, which this server does not have: {known.not_buildable}"
            )
        else:
            why = (
                f"the runner profile {profile!r}, which this server neither builds nor has imported"
            )
        return SubmissionError(
            "runtime_unavailable",
            f"{named} needs {why}. The organizer can import a vetted image built elsewhere "
            f"(`lbd runner import IMAGE.tar --name {profile}`); {self.describe_accepted()}",
            where,
            accepted=self.accepted(),
        )


def _label(runtime: str | None) -> str:
    known = RUNTIMES.get(runtime or "")
    return known.label if known else str(runtime)

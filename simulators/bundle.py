"""The competition bundle: the data that defines a competition's tracks, phases and hidden instances.

A bundle is a directory with the layout of ``bundles/lbd2021``; every file is described in
``docs/bundle-format.md``. It records a sha256 for every file in ``MANIFEST.sha256`` (``sha256sum``
format); the loader checks every file it parses against it and validates shapes and counts, so a
truncated or edited bundle fails loudly at load time instead of producing wrong scores. The bundle
checksum (sha256 of the manifest) goes into the provenance of every result. The full structural
and content check (every file, every error named) is :mod:`simulators.bundle_verify`.

A bundle knows its own name (``competition.json``: slug, title, phases); the 2021 bundle has no such
file and gets the 2021 defaults (:data:`DEFAULT_PHASES`), its slug being its directory name.

Tracks are loaded lazily: scoring a CHEM file never parses the 480 ROBO trajectories.

This module is the :class:`Bundle` and where its names are offered; the files and the manifest
are :mod:`simulators.bundle_files`, ``competition.json`` :mod:`simulators.competition_spec`, the
tracks' data types :mod:`simulators.tracks`, and their parsing :mod:`simulators.bundle_loading`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

from simulators.bundle_files import (
    MANIFEST_NAME,
    BundleError,
    BundleReader,
    broken,
    read_manifest,
    sha256_file,
    write_manifest,
)
from simulators.bundle_loading import load_chem, load_robo
from simulators.competition_spec import (
    BUNDLE_FORMAT,
    DEFAULT_PHASES,
    SLUG_PATTERN,
    CompetitionSpec,
    competition_problems,
    default_title,
    parse_competition,
)
from simulators.image_policy import CompetitionImages, ImagePolicyError, parse_image_policy
from simulators.names import PHASES, TRACKS, PhaseName, phase_selector
from simulators.tracks import (
    KIND_NICKNAMES,
    ROBOT_KINDS,
    Baselines,
    ChemInstance,
    ChemTrack,
    FloatArray,
    RoboSystem,
    RoboTrack,
    RoboTrajectory,
    full_observation_columns,
)

__all__ = [
    "BUNDLE_FORMAT",
    "COMPETITION_NAME",
    "IMAGE_POLICY_FILE",
    "KIND_NICKNAMES",
    "MANIFEST_NAME",
    "PHASES",
    "ROBOT_KINDS",
    "SLUG_PATTERN",
    "TRACKS",
    "Baselines",
    "Bundle",
    "BundleError",
    "ChemInstance",
    "ChemTrack",
    "FloatArray",
    "PhaseName",
    "RoboSystem",
    "RoboTrack",
    "RoboTrajectory",
    "competition_problems",
    "default_bundle_path",
    "full_observation_columns",
    "load_bundle",
    "write_manifest",
]

COMPETITION_NAME = "competition.json"
#: the competition's ROBO image policy (optional; see simulators.image_policy)
IMAGE_POLICY_FILE = "robo/images.json"


class Bundle:
    """A loaded, verified competition bundle. Tracks are parsed on first access."""

    def __init__(self, root: Path) -> None:
        self.root = root
        manifest_path = root / MANIFEST_NAME
        self._reader = BundleReader(root, read_manifest(root))
        self.checksum = hashlib.sha256(manifest_path.read_bytes()).hexdigest()
        self.competition = self._load_competition()
        #: the competition's slug (``competition.json``; else the directory name, e.g. lbd2021)
        self.name = self.competition.slug

    def _load_competition(self) -> CompetitionSpec:
        if (self.root / COMPETITION_NAME).exists() or COMPETITION_NAME in self._reader.manifest:
            return parse_competition(
                self._reader.json(COMPETITION_NAME), str(self.root / COMPETITION_NAME)
            )
        slug = self.root.name
        return CompetitionSpec(slug, default_title(slug), DEFAULT_PHASES, {})

    @property
    def title(self) -> str:
        return self.competition.title

    def data(self, rel: str) -> bytes:
        """The bytes of the bundle file ``rel``, checked against the manifest."""
        return self._reader.data(rel)

    def json(self, rel: str) -> Any:
        """The bundle JSON file ``rel``, checked against the manifest."""
        return self._reader.json(rel)

    @cached_property
    def chem(self) -> ChemTrack:
        return load_chem(self._reader)

    @cached_property
    def robo(self) -> RoboTrack:
        return load_robo(self._reader)

    @cached_property
    def image_policy(self) -> CompetitionImages | None:
        """The ROBO image policy, ``robo/images.json`` (None when the bundle has none); checked by
        :meth:`verify` and when the server loads the competition."""
        if IMAGE_POLICY_FILE not in self._reader.manifest:
            return None
        try:
            return parse_image_policy(
                self._reader.json(IMAGE_POLICY_FILE), self.root / IMAGE_POLICY_FILE
            )
        except ImagePolicyError as exc:
            raise BundleError(str(exc)) from None

    def files(self) -> Iterator[str]:
        """Relative paths of every file the manifest records."""
        return iter(sorted(self._reader.manifest))

    def verify(self) -> None:
        """Check every file of the manifest (including training data), not only the scored ones."""
        for rel in self.files():
            path = self._reader.path(rel)
            if sha256_file(path) != self._reader.manifest[rel]:
                raise broken(path, f"sha256 does not match {MANIFEST_NAME}")
        extra = {
            p.relative_to(self.root).as_posix()
            for p in self.root.rglob("*")
            if p.is_file() and p.name != MANIFEST_NAME
        } - set(self._reader.manifest)
        if extra:
            raise broken(self.root, f"files not in the manifest: {sorted(extra)[:5]}")
        _ = self.image_policy  # a policy that does not parse is a broken bundle too


def load_bundle(path: str | Path) -> Bundle:
    """Open a bundle directory; raises :class:`BundleError` with the file and the rule broken."""
    root = Path(path)
    if not root.is_dir():
        raise BundleError(f"broken bundle: {root}: not a directory")
    return Bundle(root.resolve())


def default_bundle_path() -> Path:
    """The 2021 bundle shipped with the product (``bundles/lbd2021`` in a checkout)."""
    return Path(__file__).resolve().parent.parent / "bundles" / "lbd2021"


def phases_of(phase: PhaseName) -> Sequence[str]:
    """The concrete phases a phase selector covers."""
    return PHASES if phase == "all" else (phase_selector(phase),)

"""A competition's ROBO image policy: which runner profile each ``metadata`` image name gets.

2021 submissions name a Docker image in their ``metadata`` file. No registry is reachable where we
evaluate, so a name can only *select* one of the server's runner profiles; which name selects
which, and what a name the competition does not list gets, is the competition's to say. A bundle
declares it in ``robo/images.json``::

    {
      "description": "...",
      "images": {"docker.io/org/image:latest": "2021", "docker.io/org/r-image:latest": "r"},
      "unknown_images": {"action": "run", "profile": "2021"},
      "default_profile": "current"
    }

``images`` maps name patterns (``fnmatch``) to profile names; a profile the server neither builds
nor has imported (e.g. ``julia``) makes the name a clear refusal. ``unknown_images``: ``run`` on
the named profile with a warning, or ``refuse``. ``default_profile``: for an upload that names no
image. The organizer's allowlist file adds to this (see ``sandbox.images``). This module only
reads and checks the file's shape; the sandbox knows which profiles exist.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

__all__ = [
    "UNKNOWN_ACTIONS",
    "CompetitionImages",
    "ImagePolicyError",
    "UnknownAction",
    "parse_image_policy",
]

UnknownAction = Literal["run", "refuse"]
UNKNOWN_ACTIONS: Final[tuple[UnknownAction, ...]] = ("run", "refuse")
_KEYS: Final = frozenset({"description", "images", "unknown_images", "default_profile"})


class ImagePolicyError(ValueError):
    """``robo/images.json`` is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class CompetitionImages:
    """The image policy a competition bundle declares (``robo/images.json``)."""

    #: (name pattern as written, profile name), in the file's order: the first match wins
    images: tuple[tuple[str, str], ...]
    unknown_action: UnknownAction
    #: the profile unknown names run on (``unknown_action == "run"``)
    unknown_profile: str | None
    #: the profile of an upload that names no image; None: the server's default
    default_profile: str | None
    description: str = ""


def parse_image_policy(raw: Any, where: Path | str) -> CompetitionImages:
    """Check the decoded JSON of ``robo/images.json``; raises :class:`ImagePolicyError`."""

    def fail(message: str) -> ImagePolicyError:
        return ImagePolicyError(f"broken bundle: {where}: {message}")

    if not isinstance(raw, dict):
        raise fail("expected a JSON object")
    unknown_keys = set(raw) - _KEYS
    if unknown_keys:
        raise fail(f"unknown key(s) {sorted(unknown_keys)}; expected {sorted(_KEYS)}")
    images = raw.get("images", {})
    if not isinstance(images, dict) or not all(
        isinstance(k, str) and k.strip() and isinstance(v, str) and v.strip()
        for k, v in images.items()
    ):
        raise fail("'images' must map image names (or patterns) to runner profile names")
    unknown = raw.get("unknown_images", {"action": "refuse"})
    if not isinstance(unknown, dict) or unknown.get("action") not in UNKNOWN_ACTIONS:
        raise fail(f"'unknown_images' must be an object whose 'action' is one of {UNKNOWN_ACTIONS}")
    action: UnknownAction = "run" if unknown["action"] == "run" else "refuse"
    profile = unknown.get("profile")
    if action == "run" and not (isinstance(profile, str) and profile.strip()):
        raise fail("'unknown_images' with action 'run' must name the 'profile' they run on")
    if set(unknown) - {"action", "profile"}:
        raise fail("'unknown_images' holds only 'action' and 'profile'")
    default = raw.get("default_profile")
    if default is not None and not (isinstance(default, str) and default.strip()):
        raise fail("'default_profile' must be a runner profile name")
    description = raw.get("description", "")
    return CompetitionImages(
        images=tuple((k.strip(), v.strip()) for k, v in images.items()),
        unknown_action=action,
        unknown_profile=profile.strip() if action == "run" and isinstance(profile, str) else None,
        default_profile=default.strip() if isinstance(default, str) else None,
        description=description if isinstance(description, str) else "",
    )

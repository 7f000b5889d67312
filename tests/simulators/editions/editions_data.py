"""Small editions for tests: few systems, robots and training files, so that tests stay fast."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from simulators.bundle import Bundle, default_bundle_path, load_bundle
from simulators.editions.generate import EditionOptions, new_edition

SOURCE = default_bundle_path()
SMALL: dict[str, Any] = {
    "chem_systems": 2,
    "robots": 3,
    "chem_instances": 8,
    "chem_training": 3,
    "robo_training": 3,
}


def small_options(seed: int, **overrides: Any) -> EditionOptions:
    return EditionOptions(seed=seed, **{**SMALL, **overrides})


def small_edition(out: Path, seed: int, **overrides: Any) -> Bundle:
    return new_edition(out, load_bundle(SOURCE), small_options(seed, **overrides))


def tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` by relative path."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}

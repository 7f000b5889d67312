"""``lbd bundle new``: write a complete new edition of a competition from its simulators.

The new bundle has the source bundle's structure and numerics (time grids, solvers, control
matrix, harness constants, phase settings) and new data: CHEM systems, instances and training data
(:mod:`simulators.editions.chem_edition`), ROBO robots, targets, baselines and training data
(:mod:`simulators.editions.robo_edition`), plus ``competition.json`` (its own slug and title),
``README.md`` and the manifest. Nothing depends on the output path, the time, the machine's
parallelism or the order robots finish in: the same seed writes the same bytes.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from simulators.bundle import (
    BUNDLE_FORMAT,
    COMPETITION_NAME,
    SLUG_PATTERN,
    Bundle,
    BundleError,
    full_observation_columns,
    load_bundle,
    write_manifest,
)
from simulators.editions import robo_edition
from simulators.editions.chem_edition import ChemPlan, build_chem
from simulators.editions.formats import json_text
from simulators.editions.robo_edition import RoboPlan, RobotFiles
from simulators.editions.robots import SET_WORDS
from simulators.names import TRACKS

__all__ = ["EditionError", "EditionOptions", "new_edition", "parse_hide"]

#: bumped whenever a recipe changes what a seed produces
GENERATOR_VERSION: Final = 1
MAX_ROBOTS: Final = 4 * len(SET_WORDS)
CHEM_SPECIES: Final = tuple(f"Z{i}" for i in range(1, 15))
ROBO_HIDEABLE: Final = tuple(c for c in full_observation_columns(3) if c not in ("X", "Y"))

Progress = Callable[[str], None]


class EditionError(ValueError):
    """The options do not describe an edition that can be made (the message names the option)."""


@dataclass(frozen=True)
class EditionOptions:
    """What ``lbd bundle new`` was asked for (defaults: 2021's sizes)."""

    seed: int
    chem_systems: int = 12
    robots: int = 24
    chem_instances: int = 50
    chem_training: int = 20
    robo_training: int = 50
    hide_chem: tuple[str, ...] = ()
    hide_robo: tuple[str, ...] = ()
    slug: str | None = None
    title: str | None = None
    jobs: int = 1

    @property
    def resolved_slug(self) -> str:
        return self.slug or f"edition-{self.seed}"

    @property
    def resolved_title(self) -> str:
        return self.title or f"Learning by Doing, generated edition {self.seed}"


def parse_hide(values: Sequence[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``--hide`` values (``chem:Z9,Z13``, ``robo:dX1,dY1``; repeatable) as (chem, robo) names."""
    chem: list[str] = []
    robo: list[str] = []
    for value in values:
        track, sep, names = value.partition(":")
        if not sep or track not in TRACKS:
            raise EditionError(
                f"--hide {value!r}: expected chem:NAME[,NAME...] or robo:NAME[,NAME...]"
            )
        for name in (n.strip() for n in names.split(",")):
            if track == "chem":
                if name not in CHEM_SPECIES:
                    raise EditionError(
                        f"--hide chem:{name}: a CHEM species Z1..Z14 (SPEC.md 1.1; Y is what is "
                        "scored and stays visible)"
                    )
                chem.append(name)
            else:
                if name not in ROBO_HIDEABLE:
                    raise EditionError(
                        f"--hide robo:{name}: one of {', '.join(ROBO_HIDEABLE)} (the end "
                        "effector X, Y stays visible: it is the tracked position)"
                    )
                robo.append(name)
    return tuple(dict.fromkeys(chem)), tuple(dict.fromkeys(robo))


def _check(options: EditionOptions) -> None:
    if not 0 <= options.seed < 2**63:
        raise EditionError("--seed: a non-negative integer")
    if options.chem_systems < 2:
        raise EditionError("--chem-systems: at least 2 (a validation and a final system)")
    if not 3 <= options.robots <= MAX_ROBOTS:
        raise EditionError(f"--robots: from 3 (one of each kind) to {MAX_ROBOTS}")
    for name in ("chem_instances", "chem_training", "robo_training"):
        if getattr(options, name) < 1:
            raise EditionError(f"--{name.replace('_', '-')}: at least 1")
    if not SLUG_PATTERN.match(options.resolved_slug):
        raise EditionError("--slug: 2-64 lower-case letters, digits and '-'")
    if options.jobs < 1:
        raise EditionError("--jobs: at least 1")


def _build_robot_job(args: tuple[Any, ...]) -> RobotFiles:
    track, system, shapes, plan = args
    return robo_edition.build_robot(track, system, shapes, plan)


def _robots(
    source: Bundle, plan: RoboPlan, jobs: int, progress: Progress
) -> tuple[Any, list[RobotFiles]]:
    track, shapes = robo_edition.plan_robots(source, plan)
    work = [(track, system, shapes, plan) for system in track.systems]
    done: list[RobotFiles] = []
    if jobs == 1:
        for i, args in enumerate(work, 1):
            done.append(_build_robot_job(args))
            progress(f"robo: {i}/{len(work)} robots")
        return track, done
    context = multiprocessing.get_context("spawn")  # a clean interpreter: BLAS pinned on import
    with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=context) as pool:
        for i, part in enumerate(pool.map(_build_robot_job, work), 1):
            done.append(part)
            progress(f"robo: {i}/{len(work)} robots")
    return track, done


def _competition(source: Bundle, options: EditionOptions) -> dict[str, Any]:
    spec = source.competition
    return {
        "format": BUNDLE_FORMAT,
        "slug": options.resolved_slug,
        "title": options.resolved_title,
        "phases": {
            name: {
                "title": phase.title,
                "visibility": phase.visibility,
                "quota": phase.quota,
                "counting": phase.counting,
                "opens": None if phase.opens is None else phase.opens.isoformat(),
                "closes": None if phase.closes is None else phase.closes.isoformat(),
            }
            for name, phase in spec.phases.items()
        },
        "budgets": {track: dict(values) for track, values in spec.budgets.items()},
        "generator": {
            "tool": "lbd bundle new",
            "version": GENERATOR_VERSION,
            "seed": options.seed,
            "from": {"name": source.name, "checksum": source.checksum},
            "chem": {
                "systems": options.chem_systems,
                "instances_per_system": options.chem_instances,
                "training_per_system": options.chem_training,
                "hidden_species": list(options.hide_chem),
            },
            "robo": {
                "robots": options.robots,
                "training_per_robot": options.robo_training,
                "hidden_columns": list(options.hide_robo),
            },
        },
    }


def _readme(source: Bundle, options: EditionOptions) -> str:
    hidden = []
    if options.hide_chem:
        hidden.append(f"CHEM species {', '.join(options.hide_chem)}")
    if options.hide_robo:
        hidden.append(f"ROBO observation columns {', '.join(options.hide_robo)}")
    return (
        f"# {options.resolved_title}\n\n"
        f"A competition bundle generated by `lbd bundle new --seed {options.seed}` from "
        f"`{source.name}` (checksum {source.checksum}). Its layout and every file are described "
        "in lbd-eval's `docs/bundle-format.md`, which also says how each part was generated and "
        "where the recipe is 2021's (`bundles/lbd2021/SPEC.md`) and where it is lbd-eval's own.\n\n"
        f"* CHEM: {options.chem_systems} systems x {options.chem_instances} instances, "
        f"{options.chem_training} training trajectories per system.\n"
        f"* ROBO: {options.robots} robots x 20 target trajectories, "
        f"{options.robo_training} training trajectories per robot.\n"
        f"* Hidden from participants: {'; '.join(hidden) if hidden else 'nothing'}.\n\n"
        "`lbd bundle verify PATH` checks it; `lbd bundle check PATH` scores the zero input and the "
        "oracle on every instance and target.\n"
    )


def _notice(source: Bundle) -> bytes | None:
    """Where the numerics an edition copies come from: the source's own NOTICE, if it has one."""
    if "NOTICE" not in set(source.files()):
        return None
    head = (
        f"This edition was generated by lbd-eval (`lbd bundle new`) from the bundle {source.name} "
        f"(checksum {source.checksum}). Its data is new, drawn from lbd-eval's simulators; taken from "
        f"{source.name} are robo/harness.json, robo/images.json and the numerical constants of chem/systems.json and "
        "robo/systems.json (time grids, solver settings, the control matrix B, the confounding "
        f"matrix AA, gravity). The NOTICE of {source.name} follows.\n\n"
    )
    return head.encode() + source.data("NOTICE")


def new_edition(
    out: Path,
    source: Bundle,
    options: EditionOptions,
    progress: Progress = lambda _message: None,
) -> Bundle:
    """Generate the edition into ``out`` (which must not exist or be empty) and load it."""
    _check(options)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise EditionError(f"{out}: exists and is not an empty directory")
    chem_plan = ChemPlan(
        options.seed, options.chem_systems, options.chem_instances, options.chem_training,
        options.hide_chem,
    )  # fmt: skip
    robo_plan = RoboPlan(options.seed, options.robots, options.robo_training, options.hide_robo)
    files = build_chem(source, chem_plan)
    progress(f"chem: {options.chem_systems} systems written")
    track, robots = _robots(source, robo_plan, options.jobs, progress)
    files.update(robo_edition.assemble(source, track, robots))
    files[COMPETITION_NAME] = json_text(_competition(source, options))
    files["README.md"] = _readme(source, options).encode()
    notice = _notice(source)
    if notice is not None:
        files["NOTICE"] = notice
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    staging.chmod(0o755)
    try:
        for rel in sorted(files):
            path = staging / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(files[rel])
        write_manifest(staging)
        if out.exists():
            out.rmdir()
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    try:
        return load_bundle(out)
    except BundleError as exc:  # the generator's own bug: say so plainly
        raise RuntimeError(f"the generated bundle does not load: {exc}") from exc

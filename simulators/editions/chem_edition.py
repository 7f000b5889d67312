"""The CHEM track of a new edition: ``chem/`` with systems, instances, template and training data.

Numerics (time grid, control matrix B, clip box, solver, noise level, the confounding matrix AA of
the confounded design) are the source bundle's; systems, the observation permutation, instances,
targets and training data are drawn (:mod:`simulators.editions.chem_recipe`). Targets of rules 0
and 1 are simulated exactly as the scorer simulates (so the control that made a target scores
``J_dev = 0`` up to its 6-decimal rounding).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from simulators.bundle import Bundle, ChemTrack
from simulators.editions import chem_recipe as recipe
from simulators.editions.formats import csv_text, exact, f6, json_text
from simulators.editions.seeds import (
    CHEM_INSTANCE,
    CHEM_TRAINING,
    item_id,
    item_seed,
    rng,
    stream_seed,
)

__all__ = ["ChemPlan", "build_chem"]

TRAINING_RULES: Final = {
    0: "X0 = U(0,1)^2 iid (15), u ~ N(0, 2^2) iid (8), independent",
    1: "confounded: v = AA H + eps, H ~ N(0, I_10); X0 = v[0:15]^2, u = v[15:23]",
}
TARGET_RULES: Final = {
    0: "Y(80) of the reference simulation after an impulse u ~ N(0, 2^2), rounded to 6 decimals",
    1: "Y(80) of the reference simulation after impulse u = [0,0,0,0,s,s,-s,-s], "
    "s = sign*U(3,6), rounded to 6 decimals",
    2: "round(2.5 * U(0,1), 6), no simulation",
}
SPECIES: Final = ("Y", *(f"Z{i}" for i in range(1, 15)))


@dataclass(frozen=True)
class ChemPlan:
    seed: int
    n_systems: int
    n_instances: int
    n_training: int
    hidden: tuple[str, ...]


def _columns(mask: Sequence[int], hidden: Sequence[str]) -> list[tuple[str, int]]:
    """The CSV columns participants see, ``(name, internal index)``: Y, then X1..X14 minus the
    hidden species (the others keep their numbers)."""
    return [
        ("Y" if j == 0 else f"X{j}", int(m)) for j, m in enumerate(mask) if SPECIES[m] not in hidden
    ]


def build_chem(source: Bundle, plan: ChemPlan) -> dict[str, bytes]:
    """The files of ``chem/`` (relative path -> bytes)."""
    track = source.chem
    spec = source.json("chem/systems.json")
    confounding = np.array(spec["confounding_matrix_AA"], dtype=np.float64)
    noise_sigma = float(spec["noise_sigma"])
    systems = recipe.draw_systems(rng(stream_seed(plan.seed, "chem/systems")), plan.n_systems)
    mask = recipe.draw_observation_mask(rng(stream_seed(plan.seed, "chem/observation-mask")))
    columns = _columns(mask, plan.hidden)
    files: dict[str, bytes] = {}

    instance_rows, template_rows = _instances(track, plan, systems, mask, columns)
    files["chem/test_instances.csv"] = instance_rows
    files["chem/starter_kit/submission_template.csv"] = template_rows
    files["chem/starter_kit/README.md"] = _starter_readme(plan, columns, len(systems)).encode()
    files.update(_training(track, plan, systems, mask, columns, confounding, noise_sigma))
    files["chem/systems.json"] = json_text(_systems_json(spec, systems, mask, plan.hidden))
    files["chem/phases.json"] = json_text(_phases_json(systems, plan.n_instances))
    return files


def _instances(
    track: ChemTrack,
    plan: ChemPlan,
    systems: Sequence[recipe.ChemSystemDraw],
    mask: Sequence[int],
    columns: list[tuple[str, int]],
) -> tuple[bytes, bytes]:
    offset = stream_seed(plan.seed, "chem/instances")
    draws = [
        (
            system,
            r,
            recipe.draw_instance(
                item_seed(offset, system.sysid, r, CHEM_INSTANCE), system.corind[1]
            ),
        )
        for system in systems
        for r in range(plan.n_instances)
    ]
    simulated = [i for i, (_, _, d) in enumerate(draws) if d.control is not None]
    unrounded: dict[int, float] = {}
    if simulated:
        result = recipe.simulate(
            track,
            np.array([draws[i][2].x0 for i in simulated]),
            np.array([draws[i][0].rates for i in simulated]),
            np.array([draws[i][2].control for i in simulated]),
        )
        unrounded = {i: float(y) for i, y in zip(simulated, result.observed[:, 0, -1], strict=True)}
    header = [
        "ID", "System", "sysid", "repetition", "phase", "noise_seed",
        *(f"x0_{s}" for s in SPECIES), "target", "target_unrounded",
        *(f"target_gen_U{j}" for j in range(1, 9)),
    ]  # fmt: skip
    rows, template = [], []
    for i, (system, r, draw) in enumerate(draws):
        if draw.control is not None:
            target = round(unrounded[i], recipe.TARGET_DECIMALS)
            gen = [exact(u) for u in draw.control]
            raw = exact(unrounded[i])
        else:
            assert draw.random_target is not None
            target, gen, raw = draw.random_target, [""] * 8, ""
        if not np.isfinite(target):
            raise RuntimeError(f"{system.name} instance {r}: the target is not finite")
        x0 = [float(v) for v in draw.x0]
        ident = item_id(
            "lbd-edition",
            plan.seed,
            "chem-test",
            system.name,
            system.rates,
            tuple(mask),
            x0,
            target,
        )
        rows.append(
            [ident, system.name, str(system.sysid), str(r), system.phase, str(draw.noise_seed),
             *(exact(v) for v in x0), exact(target), raw, *gen]
        )  # fmt: skip
        observed = [f6(x0[m]) for _, m in columns]
        template.append(
            [ident, system.name, f6(0.0), observed[0], f6(target), *observed[1:], *[""] * 8]
        )
    template_header = [
        "ID",
        "System",
        "t",
        "Y",
        "target",
        *(c for c, _ in columns[1:]),
        *(f"U{j}" for j in range(1, 9)),
    ]
    return csv_text(header, rows), csv_text(template_header, template)


def _training(
    track: ChemTrack,
    plan: ChemPlan,
    systems: Sequence[recipe.ChemSystemDraw],
    mask: Sequence[int],
    columns: list[tuple[str, int]],
    confounding: np.ndarray,
    noise_sigma: float,
) -> dict[str, bytes]:
    offset = stream_seed(plan.seed, "chem/training")
    draws = [
        (
            system,
            r,
            recipe.draw_training(
                item_seed(offset, system.sysid, r, CHEM_TRAINING), system.corind[0], confounding
            ),
        )
        for system in systems
        for r in range(plan.n_training)
    ]
    files: dict[str, bytes] = {}
    if not draws:
        return files
    result = recipe.simulate(
        track,
        np.array([d.x0 for _, _, d in draws]),
        np.array([s.rates for s, _, _ in draws]),
        np.array([d.control for _, _, d in draws]),
    )
    header = [
        "ID",
        "System",
        "t",
        "Y",
        "target",
        *(c for c, _ in columns[1:]),
        *(f"U{j}" for j in range(1, 9)),
    ]
    observed_index = [m for _, m in columns]
    for (system, r, draw), coarse in zip(draws, result.coarse, strict=True):
        observed = recipe.noisy(coarse[:, list(mask)].T, draw.noise_seed, noise_sigma)
        by_species = {int(m): observed[j] for j, m in enumerate(mask)}
        ident = item_id(
            "lbd-edition", plan.seed, "chem-training", system.name, r, [float(v) for v in draw.x0]
        )
        controls = [f6(u) for u in draw.control]
        rows = []
        for k, t in enumerate(track.timegrid):
            values = [f6(by_species[m][k]) for m in observed_index]
            u = controls if k < track.n_impulse_intervals else [""] * 8
            rows.append([ident, system.name, f6(t), values[0], "", *values[1:], *u])
        files[f"chem/training_data/{system.name}_instance_{r:02d}.csv"] = csv_text(header, rows)
    return files


def _systems_json(
    spec: dict[str, Any],
    systems: Sequence[recipe.ChemSystemDraw],
    mask: Sequence[int],
    hidden: Sequence[str],
) -> dict[str, Any]:
    keep = (
        "species_internal_order", "timegrid", "timegrid_formula", "n_impulse_intervals",
        "impulse_end_time", "control_dim", "control_clip", "fine_resolution_per_interval",
        "solver", "noise_sigma", "confounding_matrix_AA", "control_matrix_B", "control_matrix_B_rows",
    )  # fmt: skip
    out: dict[str, Any] = {
        "description": "Track CHEM systems of a generated edition (lbd bundle new)"
    }
    for key in keep:
        if key in spec:
            out[key] = spec[key]
    out["observation_mask"] = list(mask)
    out["csv_column_to_internal_index"] = {
        ("Y" if j == 0 else f"X{j}"): int(m) for j, m in enumerate(mask) if SPECIES[m] not in hidden
    }
    out["hidden_species"] = sorted(hidden, key=lambda z: int(z[1:]))
    out["systems"] = [
        {
            "name": s.name,
            "sysid": s.sysid,
            "phase": s.phase,
            "rates_k1_to_k10": list(s.rates),
            "corind": list(s.corind),
            "rate_regime": s.regime,
            "training_generation": TRAINING_RULES[s.corind[0]],
            "test_target_rule": TARGET_RULES[s.corind[1]],
        }
        for s in systems
    ]
    return out


def _phases_json(systems: Sequence[recipe.ChemSystemDraw], n_instances: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for phase in ("final", "validation"):
        chosen = [s for s in systems if s.phase == phase]
        out[phase] = {"sysids": [s.sysid for s in chosen], "systems": [s.name for s in chosen]}
    out["instances_per_system"] = n_instances
    return out


def _starter_readme(plan: ChemPlan, columns: list[tuple[str, int]], n_systems: int) -> str:
    hidden = (
        f"This edition hides {len(plan.hidden)} of the 14 species: their columns are left out of "
        "the template and the training data (the other columns keep their numbers).\n"
        if plan.hidden
        else ""
    )
    return (
        "# CHEM starter kit\n\n"
        f"`submission_template.csv` has one row per instance ({n_systems} systems x "
        f"{plan.n_instances}): its ID, the system, the observed initial state at t = 0 "
        f"({', '.join(c for c, _ in columns)}) and the target y* of Y. Fill in U1..U8, the "
        "constant inflow applied during the first three grid intervals, and upload the CSV.\n\n"
        "The training data (a separate download) holds noisy observed trajectories of every "
        "system on the 20 grid times with the controls that were applied.\n\n" + hidden
    )

"""The ROBO budgets a bundle's ``competition.json`` sets, checked against :class:`Budgets`.

:func:`simulators.bundle_verify.verify_bundle` knows the file formats but not the harness: this is
the check it is given as ``extra`` wherever a bundle is verified (``lbd bundle verify``, adding a
competition to a server), so an unknown budget name or an out-of-range value is reported with the
other problems instead of failing the first ROBO evaluation.
"""

from __future__ import annotations

import dataclasses

from sandbox.budgets import Budgets
from simulators.bundle import Bundle
from simulators.bundle_verify import Report

__all__ = ["check_budgets"]


def check_budgets(loaded: Bundle, report: Report) -> None:
    """The phase budgets of ``competition.json`` are fields of the runner's Budgets, in range."""
    budgets = loaded.competition.budgets
    if budgets.get("chem"):
        report.add("competition.json", "budgets.chem", "CHEM is scored in the worker: no budgets")
    overrides = dict(budgets.get("robo", {}))
    known = {f.name for f in dataclasses.fields(Budgets)}
    for name in sorted(set(overrides) - known):
        report.add(
            "competition.json",
            f"budgets.robo.{name}",
            f"not a budget; one of {', '.join(sorted(known))}",
        )
        overrides.pop(name)
    try:
        Budgets.from_track(loaded.robo, **overrides)
    except (TypeError, ValueError) as exc:
        report.add("competition.json", "budgets.robo", str(exc))

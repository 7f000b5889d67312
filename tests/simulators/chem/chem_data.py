"""Paths of the real CHEM files in the shipped bundle, shared by the CHEM tests."""

from __future__ import annotations

from simulators.bundle import default_bundle_path

BUNDLE = default_bundle_path()
AJOO = BUNDLE / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv"
TEMPLATE = BUNDLE / "chem" / "starter_kit" / "submission_template.csv"
GOLDEN = BUNDLE / "golden" / "chem"

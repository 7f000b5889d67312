"""Plots of one evaluation's result, as pure functions of its arrays (matplotlib, Agg, no pyplot).

:data:`PLOT_VERSION` is part of every cache key: bump it whenever a figure's content changes, so
cached images of old results are re-rendered instead of served stale.
"""

from __future__ import annotations

__all__ = ["PLOT_VERSION"]

PLOT_VERSION = "3"

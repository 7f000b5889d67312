"""Figure -> image bytes, without pyplot's global state (safe to call from several threads).

Every figure is a fresh :class:`matplotlib.figure.Figure` with its own Agg canvas; nothing touches
``matplotlib.pyplot``, whose global figure registry is neither thread-safe nor needed in a server.
"""

from __future__ import annotations

import io
from typing import Literal

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

ImageFormat = Literal["png", "svg"]
FORMATS: tuple[ImageFormat, ...] = ("png", "svg")
MEDIA_TYPES: dict[str, str] = {"png": "image/png", "svg": "image/svg+xml"}

# Colours: readable on white and distinguishable for the common colour-vision deficiencies
# (Okabe-Ito); target always dashed so it reads without colour too.
TARGET = "#555555"
REALIZED = "#0072B2"
ERROR = "#D55E00"
EFFORT = "#009E73"
WINDOW = "#E69F00"
DPI = 100


def pixels(inches: tuple[float, float]) -> tuple[int, int]:
    """The PNG size in pixels of a figure of ``inches`` (what ``<img width height>`` should say)."""
    return (int(inches[0] * DPI), int(inches[1] * DPI))  # Agg truncates, as here


def new_figure(width_in: float, height_in: float) -> Figure:
    """A new figure with its own Agg canvas and the pages' base style."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    fig.patch.set_facecolor("white")
    return fig


def to_bytes(fig: Figure, fmt: ImageFormat) -> bytes:
    """Encode ``fig`` as PNG or SVG. Metadata that changes per run (dates) is left out."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown image format {fmt!r}: expected one of {', '.join(FORMATS)}")
    buffer = io.BytesIO()
    metadata: dict[str, str | None] = (
        {"Software": None} if fmt == "png" else {"Date": None, "Creator": None}
    )
    fig.savefig(buffer, format=fmt, metadata=metadata)
    return buffer.getvalue()

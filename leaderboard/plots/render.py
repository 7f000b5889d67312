"""Figure -> image bytes, without pyplot's global state (safe to call from several threads).

Every figure is a fresh :class:`matplotlib.figure.Figure` with its own Agg canvas; nothing touches
``matplotlib.pyplot``, whose global figure registry is neither thread-safe nor needed in a server.

Sizes are designed in page pixels: a figure of ``w`` x ``h`` inches shows at ``100 w`` x ``100 h``
CSS pixels (:data:`CSS_PX_PER_INCH`), so text set in points has a known size on the page (10 pt is
14 CSS px), and its PNG is drawn at twice that (:data:`DPI`), sharp on high-density screens and
when zoomed.
"""

from __future__ import annotations

import io
from typing import Literal

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

__all__ = [
    "BASELINE",
    "EFFORT",
    "ERROR",
    "FORMATS",
    "LATE",
    "LEGEND_PT",
    "MEDIA_TYPES",
    "REALIZED",
    "TARGET",
    "TICK_PT",
    "TITLE_PT",
    "WINDOW",
    "ImageFormat",
    "margins",
    "new_figure",
    "pixels",
    "png_pixels",
    "style",
    "to_bytes",
]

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
LATE = "#A4161A"
BASELINE = "#8A8A8A"
#: CSS pixels per figure inch: what the page's ``<img width height>`` say
CSS_PX_PER_INCH = 100
#: PNG pixels per figure inch: twice the page size
DPI = 200
#: text sizes in points (x 1.39 = CSS px on the page)
TITLE_PT = 11.5
LABEL_PT = 10.5
TICK_PT = 9.5
LEGEND_PT = 9.5


def pixels(inches: tuple[float, float]) -> tuple[int, int]:
    """The size in CSS pixels of a figure of ``inches`` (what ``<img width height>`` say)."""
    return (int(inches[0] * CSS_PX_PER_INCH), int(inches[1] * CSS_PX_PER_INCH))


def png_pixels(inches: tuple[float, float]) -> tuple[int, int]:
    """The PNG's own size in pixels (Agg truncates, as here)."""
    return (int(inches[0] * DPI), int(inches[1] * DPI))


def margins(
    fig: Figure,
    *,
    left: float = 0.8,
    right: float = 0.2,
    bottom: float = 0.6,
    top: float = 0.45,
) -> dict[str, float]:
    """Gridspec position arguments for margins given in inches (room for labels and titles)."""
    width, height = fig.get_size_inches()
    return {
        "left": left / width,
        "right": 1 - right / width,
        "bottom": bottom / height,
        "top": 1 - top / height,
    }


def style(ax: Axes, *, grid: bool = True) -> None:
    """The pages' axes style: readable tick labels, a light grid."""
    ax.tick_params(labelsize=TICK_PT)
    ax.xaxis.label.set_fontsize(LABEL_PT)
    ax.yaxis.label.set_fontsize(LABEL_PT)
    if grid:
        ax.grid(True, lw=0.5, alpha=0.5)


def new_figure(width_in: float, height_in: float) -> Figure:
    """A new figure with its own Agg canvas and the pages' base style.

    Margins are fixed (:func:`margins`), not solved by a layout engine: the sizes of the text
    are known, and constrained layout tripled the time of a 2x PNG."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    fig.patch.set_facecolor("white")
    return fig


def to_bytes(fig: Figure, fmt: ImageFormat) -> bytes:
    """Encode ``fig`` as PNG or SVG. Metadata that changes per run (dates) is left out.

    PNGs are stored in 256 colours (an octree palette, no dithering): plots are flat colours,
    lines and text, and the file is a third of the size of full colour (a 240-trajectory grid:
    300 KB instead of 850 KB), which is what a result's stored images cost in the database."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown image format {fmt!r}: expected one of {', '.join(FORMATS)}")
    buffer = io.BytesIO()
    if fmt == "png":
        canvas = fig.canvas
        assert isinstance(canvas, FigureCanvasAgg)
        canvas.draw()  # type: ignore[no-untyped-call]
        width, height = canvas.get_width_height()
        image = Image.frombuffer("RGBA", (width, height), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)  # type: ignore[no-untyped-call]
        palette = image.convert("RGB").quantize(
            colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
        )
        palette.save(buffer, "PNG")
        return buffer.getvalue()
    fig.savefig(buffer, format=fmt, metadata={"Date": None, "Creator": None})
    return buffer.getvalue()

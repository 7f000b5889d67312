"""Plots render real images from result arrays (2021 bundle targets), survive NaN and early ends,
and the disk cache renders each (result, kind, item, version, format) once."""

from __future__ import annotations

import io
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from leaderboard.plots import PLOT_VERSION
from leaderboard.plots.cache import PlotCache, plot_key
from leaderboard.plots.chem import ChemTrace, distribution_figure, instance_figure
from leaderboard.plots.render import to_bytes
from leaderboard.plots.robo import (
    RoboTrace,
    control_effort,
    grid_shape,
    short_label,
    thumbnail_grid_figure,
    tracking_error,
    trajectory_figure,
)
from simulators.bundle import default_bundle_path, load_bundle


@pytest.fixture(scope="module")
def bundle():  # type: ignore[no-untyped-def]
    return load_bundle(default_bundle_path())


def robo_traces(bundle, n: int = 24) -> list[RoboTrace]:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(7)
    out = []
    for i, t in enumerate(bundle.robo.trajectories_for("validation")[:n]):
        p = bundle.robo.system(t.system).control_dim
        positions = t.target + rng.normal(0.0, 0.01, t.target.shape)
        controls = rng.normal(0.0, 1.0, (200, p))
        if i == 1:  # ended early: the rest was never simulated
            positions[120:] = np.nan
            controls[119:] = np.nan
        if i == 2:  # diverged far away
            positions[50:] += 1e6
        out.append(RoboTrace(t.key, t.system, t.target, positions, controls, float(i)))
    return out


def image_of(png: bytes) -> Image.Image:
    image = Image.open(io.BytesIO(png))
    image.load()
    return image


def is_drawn(image: Image.Image) -> bool:
    """More than a blank canvas: many distinct colours, not just white."""
    colours = image.convert("RGB").getcolors(maxcolors=1 << 20)
    return colours is not None and len(colours) > 20


def test_tracking_error_and_effort_are_norms() -> None:
    target = np.zeros((3, 2))
    positions = np.array([[3.0, 4.0], [0.0, 0.0], [np.nan, 0.0]])
    controls = np.array([[3.0, 4.0], [1.0, 0.0]])
    trace = RoboTrace("k_000", "k", target, positions, controls)
    np.testing.assert_array_equal(tracking_error(trace)[:2], [5.0, 0.0])
    assert np.isnan(tracking_error(trace)[2])
    np.testing.assert_array_equal(control_effort(trace), [5.0, 1.0])


def test_trajectory_plot_png_and_svg(bundle) -> None:  # type: ignore[no-untyped-def]
    traces = robo_traces(bundle, 3)
    for trace in traces:  # normal, ended early, diverged
        png = to_bytes(trajectory_figure(trace), "png")
        image = image_of(png)
        assert image.format == "PNG"
        assert image.size == (900, 360)
        assert is_drawn(image)
    svg = to_bytes(trajectory_figure(traces[0]), "svg")
    root = ET.fromstring(svg)
    assert root.tag.endswith("svg")
    assert traces[0].key in svg.decode()


def test_thumbnail_grid_has_a_cell_per_trajectory(bundle) -> None:  # type: ignore[no-untyped-def]
    traces = robo_traces(bundle, 24)
    rows, columns = grid_shape(len(traces))
    assert rows * columns >= 24
    assert (rows - 1) * columns < 24
    fig = thumbnail_grid_figure(traces)
    ax = fig.axes[0]
    assert len(ax.patches) == 24  # one frame per trajectory
    labels = [t.get_text() for t in ax.texts]
    assert labels[0::2] == [short_label(t) for t in traces]  # name, then loss, per cell
    assert labels[1::2] == [f"{t.loss:.1f}" for t in traces]
    assert short_label(traces[0]).endswith(traces[0].key.rsplit("_", 1)[1])
    assert is_drawn(image_of(to_bytes(fig, "png")))


def test_grid_of_240_trajectories_is_one_axes(bundle) -> None:  # type: ignore[no-untyped-def]
    traces = robo_traces(bundle, 240)
    assert len(traces) == 240
    fig = thumbnail_grid_figure(traces)
    assert len(fig.axes) == 1
    assert len(fig.axes[0].patches) == 240


def test_chem_plots(bundle) -> None:  # type: ignore[no-untyped-def]
    grid = np.linspace(0.0, 80.0, 1901)
    rng = np.random.default_rng(3)
    traces = [
        ChemTrace(
            i.id,
            i.system,
            i.target,
            float(rng.uniform(0, 0.1)),
            float(rng.uniform(0, 0.1)),
            i.target * (1 - np.exp(-grid / 10)),
        )
        for i in bundle.chem.instances_for("validation")
    ]
    inst = image_of(to_bytes(instance_figure(traces[0], grid), "png"))
    assert is_drawn(inst)
    no_curve = ChemTrace("1!", "system_01", 0.5, float("nan"), 0.1, None)
    assert is_drawn(image_of(to_bytes(instance_figure(no_curve, grid), "png")))
    fig = distribution_figure(traces)
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == sorted(
        s.name for s in bundle.chem.systems_for("validation")
    )
    assert is_drawn(image_of(to_bytes(fig, "png")))


def test_unknown_format_is_refused(bundle) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="unknown image format"):
        to_bytes(trajectory_figure(robo_traces(bundle, 1)[0]), "gif")  # type: ignore[arg-type]


def test_cache_key_covers_every_field() -> None:
    base = plot_key("5", "trajectory", "png", "a")
    assert len(base) == 64
    others = {
        plot_key("6", "trajectory", "png", "a"),
        plot_key("5", "grid", "png", "a"),
        plot_key("5", "trajectory", "svg", "a"),
        plot_key("5", "trajectory", "png", "b"),
        plot_key("5", "trajectory", "png", None),
        plot_key("5", "trajectory", "png", "a", version=PLOT_VERSION + "x"),
    }
    assert base not in others
    assert len(others) == 6


def test_cache_renders_once_even_under_concurrency(tmp_path: Path) -> None:
    cache = PlotCache(tmp_path)
    calls = []
    gate = threading.Event()

    def render() -> bytes:
        calls.append(1)
        gate.wait(2)
        return b"PNG!"

    paths: list[Path] = []
    threads = [
        threading.Thread(target=lambda: paths.append(cache.get_or_render("1", "k", "png", render)))
        for _ in range(8)
    ]
    for t in threads:
        t.start()
    gate.set()
    for t in threads:
        t.join()
    assert len(calls) == 1
    assert cache.renders == 1
    assert len(set(paths)) == 1
    assert paths[0].read_bytes() == b"PNG!"
    assert paths[0].name == f"{plot_key('1', 'k', 'png')}.png"
    assert not list(tmp_path.rglob(".tmp-*"))
    # a new cache over the same directory (another process) reuses the file
    again = PlotCache(tmp_path)
    assert again.get_or_render("1", "k", "png", lambda: b"other") == paths[0]
    assert again.renders == 0


def test_failed_render_leaves_nothing(tmp_path: Path) -> None:
    cache = PlotCache(tmp_path)

    def boom() -> bytes:
        raise RuntimeError("no data")

    with pytest.raises(RuntimeError):
        cache.get_or_render("1", "k", "png", boom)
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]


def test_trajectory_figure_draws_the_trace_s_own_data(bundle) -> None:  # type: ignore[no-untyped-def]
    """What is drawn is the trace: target and realized path in the workspace, the tracking error
    and the control effort over time (not merely "some pixels")."""
    trace = robo_traces(bundle, 2)[1]  # ended early: NaN tail
    path, err, eff = trajectory_figure(trace).axes
    target, realized = path.lines[0], path.lines[1]
    assert target.get_label() == "target"
    assert realized.get_label() == "realized"
    np.testing.assert_array_equal(target.get_xydata(), trace.target)
    np.testing.assert_array_equal(realized.get_xydata(), trace.positions)
    (error,) = err.lines
    np.testing.assert_array_equal(error.get_ydata(), tracking_error(trace))
    np.testing.assert_allclose(error.get_xdata(), np.arange(201) * trace.dt)
    (steps,) = eff.patches
    np.testing.assert_array_equal(steps.get_data().values, control_effort(trace))  # type: ignore[attr-defined]
    assert np.isnan(control_effort(trace)[119:]).all()  # nothing drawn where nothing was sent


def test_chem_figures_draw_the_instances_own_data(bundle) -> None:  # type: ignore[no-untyped-def]
    grid = np.linspace(0.0, 80.0, 1901)
    instances = bundle.chem.instances_for("validation")[::25]  # two per system
    traces = [
        ChemTrace(i.id, i.system, i.target, 0.01 * k, 0.1 + 0.01 * k, i.target * (1 - grid / 99))
        for k, i in enumerate(instances)
    ]
    (ax,) = instance_figure(traces[3], grid).axes
    y, target = ax.lines
    np.testing.assert_array_equal(y.get_xdata(), grid)
    np.testing.assert_array_equal(y.get_ydata(), traces[3].y)  # type: ignore[arg-type]
    assert list(target.get_ydata()) == [traces[3].target] * 2
    dev, ctrl = distribution_figure(traces).axes
    systems = sorted({t.system for t in traces})
    for ax, term in ((dev, "j_dev"), (ctrl, "j_ctrl")):
        dots = [line for line in ax.lines if line.get_marker() == "o"]
        assert len(dots) == len(systems) == 6
        for row, (line, system) in enumerate(zip(dots, systems, strict=True)):
            expected = [getattr(t, term) for t in traces if t.system == system]
            np.testing.assert_array_equal(line.get_xdata(), expected)
            assert np.all(np.abs(np.asarray(line.get_ydata()) - row) <= 0.18)  # on its row

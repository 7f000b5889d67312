"""Plots render real images from result arrays (2021 bundle targets), survive NaN and early ends,
and the disk cache renders each (result, kind, item, version, format) once."""

from __future__ import annotations

import dataclasses
import io
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from leaderboard.plots import PLOT_VERSION
from leaderboard.plots.cache import PlotCache, plot_key
from leaderboard.plots.chem import (
    ChemTrace,
    controls_figure,
    distribution_figure,
    instance_figure,
)
from leaderboard.plots.render import pixels, png_pixels, to_bytes
from leaderboard.plots.robo import (
    TRAJECTORY_INCHES,
    RoboTrace,
    StepTimings,
    answer_times_figure,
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
        assert image.size == png_pixels(TRAJECTORY_INCHES) == (2300, 1320)  # twice the page size
        assert pixels(TRAJECTORY_INCHES) == (1150, 660)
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


def timings(late: tuple[int, ...] = (17,), split: bool = False) -> StepTimings:
    answer = np.full(200, 0.0004)
    answer[0] = 0.9  # the first answer includes the controller's start-up
    for k in late:
        answer[k] = 0.08
    return StepTimings(
        answer_s=answer,
        late=late,
        controller_s=answer * 0.75 if split else None,
        platform_s=answer * 0.25 if split else None,
    )


def test_trajectory_figure_draws_the_trace_s_own_data(bundle) -> None:  # type: ignore[no-untyped-def]
    """What is drawn is the trace: target and realized path in the workspace, the tracking error,
    each control component and each step's answer time (not merely "some pixels")."""
    trace = dataclasses.replace(robo_traces(bundle, 2)[1], timing=timings())  # ended early
    path, err, ctl, answers = trajectory_figure(trace).axes
    target, realized = path.lines[0], path.lines[1]
    assert target.get_label() == "target"
    assert realized.get_label() == "realized"
    np.testing.assert_array_equal(target.get_xydata(), trace.target)
    np.testing.assert_array_equal(realized.get_xydata(), trace.positions)
    (error,) = err.lines
    np.testing.assert_array_equal(error.get_ydata(), tracking_error(trace))
    np.testing.assert_allclose(error.get_xdata(), np.arange(201) * trace.dt)
    components = ctl.patches  # one staircase per control component, not only the norm
    assert [p.get_label() for p in components] == [
        f"u{j + 1}" for j in range(trace.controls.shape[1])
    ]
    for j, stairs in enumerate(components):
        np.testing.assert_array_equal(stairs.get_data().values, trace.controls[:, j])  # type: ignore[attr-defined]
    assert np.isnan(control_effort(trace)[119:]).all()  # nothing drawn where nothing was sent
    line, *_ = answers.lines
    np.testing.assert_allclose(line.get_ydata(), np.maximum(trace.timing.answer_s * 1e3, 1e-3))  # type: ignore[union-attr]
    budget = [ln for ln in answers.lines if ln.get_linestyle() == "--"]
    assert [list(b.get_ydata()) for b in budget] == [[80.0, 80.0]]
    late = [ln for ln in answers.lines if ln.get_marker() == "x"]
    assert len(late) == 1
    np.testing.assert_allclose(late[0].get_xdata(), [0.17])
    assert answers.get_yscale() == "log"


def test_the_answer_time_plot_shows_the_recorded_split_when_there_is_one() -> None:
    fig = trajectory_figure(
        RoboTrace("k_000", "k", np.zeros((201, 2)), np.zeros((201, 2)), np.zeros((200, 2)), 1.0,
                  timing=timings(split=True))
    )  # fmt: skip
    labels = [ln.get_label() for ln in fig.axes[3].lines]
    assert "controller's own" in labels
    assert "platform" in labels
    plain = trajectory_figure(
        RoboTrace("k_000", "k", np.zeros((201, 2)), np.zeros((201, 2)), np.zeros((200, 2)), 1.0,
                  timing=timings())
    )  # fmt: skip
    assert "platform" not in [ln.get_label() for ln in plain.axes[3].lines]


def test_answer_times_of_every_trajectory_with_late_steps_marked() -> None:
    runs = [timings(late=(k,)) for k in (5, 17, 199)] + [timings(late=())]
    fig = answer_times_figure(runs)
    (ax,) = fig.axes
    late = [ln for ln in ax.lines if ln.get_marker() == "x"]
    assert len(late) == 1
    np.testing.assert_array_equal(late[0].get_xdata(), [5, 17, 199])
    assert late[0].get_label() == "late steps (3): zero control"
    median = next(ln for ln in ax.lines if ln.get_label() == "median")
    assert np.median(median.get_ydata()[1:]) == pytest.approx(0.4)  # ms
    assert "4 trajectories" in ax.get_title(loc="left")
    assert is_drawn(image_of(to_bytes(fig, "png")))


def test_chem_figures_draw_the_instances_own_data(bundle) -> None:  # type: ignore[no-untyped-def]
    grid = np.linspace(0.0, 80.0, 1901)
    instances = bundle.chem.instances_for("validation")[::25]  # two per system
    u = np.array([1.0, -2.0, 12.0, 0.0, np.nan, 0.5, -11.0, 3.0])
    traces = [
        ChemTrace(
            i.id,
            i.system,
            i.target,
            0.01 * k + 0.001,
            0.1 + 0.01 * k,
            i.target * (1 - grid / 99),
            u,
        )
        for k, i in enumerate(instances)
    ]
    zero_y = np.full(1901, 0.5)
    ax, bars = instance_figure(traces[3], grid, baseline_y=zero_y).axes
    zero, y, target = ax.lines
    assert zero.get_label() == "zero control"
    np.testing.assert_array_equal(zero.get_ydata(), zero_y)
    np.testing.assert_array_equal(y.get_xdata(), grid)
    np.testing.assert_array_equal(y.get_ydata(), traces[3].y)  # type: ignore[arg-type]
    assert list(target.get_ydata()) == [traces[3].target] * 2
    # the controls as submitted: clipped to the bounds where beyond them, the value printed
    heights = [p.get_height() for p in bars.patches[:8]]
    assert heights == [1.0, -2.0, 10.0, 0.0, 0.0, 0.5, -10.0, 3.0]
    printed = [t.get_text() for t in bars.texts]
    assert printed == ["12", "-11", "empty"]
    bounds = [ln for ln in bars.lines if ln.get_linestyle() == "--"]
    assert sorted(b.get_ydata()[0] for b in bounds) == [-10.0, 10.0]
    # J_dev and J_ctrl on log axes, each instance on its system's row, the zero control beside
    baseline = [dataclasses.replace(t, j_dev=t.j_dev * 50, j_ctrl=0.0) for t in traces]
    figure = distribution_figure(traces, baseline)
    dev, ctrl = figure.axes
    assert dev.get_xscale() == ctrl.get_xscale() == "log"
    systems = sorted({t.system for t in traces})
    for ax, term, offset in ((dev, "j_dev", -0.17), (ctrl, "j_ctrl", 0.0)):
        dots = [line for line in ax.lines if line.get_marker() == "o" and len(line.get_xdata())]
        assert len(dots) == len(systems) == 6
        for row, (line, system) in enumerate(zip(dots, systems, strict=True)):
            expected = [getattr(t, term) for t in traces if t.system == system]
            np.testing.assert_array_equal(line.get_xdata(), expected)
            assert np.all(np.abs(np.asarray(line.get_ydata()) - row - offset) <= 0.1)
    assert "the zero control" in " ".join(t.get_text() for t in figure.legends[0].get_texts())


def test_controls_figure_counts_clipped_and_empty_values() -> None:
    u = np.array([1.0, -2.0, 12.0, 0.0, np.nan, 0.5, -11.0, 3.0])
    traces = [ChemTrace(str(k), "system_01", 1.0, 0.1, 0.1, None, u) for k in range(5)]
    (ax,) = controls_figure(traces).axes
    assert ax.get_title() == (
        "Controls submitted: 5 instances; 10 values outside [-10, 10], clipped; 5 empty (count as 0)"
    )
    beyond = [ln for ln in ax.lines if ln.get_marker() == "o" and ln.get_markersize() == 4]
    assert sum(len(ln.get_xdata()) for ln in beyond) == 10
    missing = controls_figure([ChemTrace("1", "s", 1.0, 0.1, 0.1)])
    assert "not recorded" in missing.axes[0].texts[0].get_text()

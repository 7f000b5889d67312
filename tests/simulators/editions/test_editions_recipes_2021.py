"""The generator's recipes regenerate the 2021 tables where SPEC.md gives 2021's seeds.

CHEM (SPEC.md 1.5-1.6): every test instance's draws (noise seed, X0, target control or random
target), every simulated target, the random systems' rates and all 240 training files to every
printed digit. ROBO (SPEC.md 2.6, 2.11): the IK seeds, the Prismatic2 and Rotational2 inverse
kinematics, the zero and oracle baselines, and the training trajectories' controller. Where 2021
cannot be regenerated from SPEC.md (the Rotational3 IK draw; the spline family's oracle baselines,
made with the spline continued one step past t = 2) the tests say so.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math

import numpy as np
import pytest

from simulators.bundle import Bundle, RoboSystem, RoboTrajectory, default_bundle_path, load_bundle
from simulators.editions import chem_recipe, oracle
from simulators.editions.seeds import CHEM_INSTANCE, CHEM_TRAINING, item_seed
from simulators.editions.workspace import ik_seed, inverse_kinematics
from simulators.robo.episode import Episode

SPECIES = ["Y", *(f"Z{i}" for i in range(1, 15))]


@pytest.fixture(scope="module")
def lbd2021() -> Bundle:
    return load_bundle(default_bundle_path())


def _rows(bundle: Bundle, rel: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(bundle.data(rel).decode())))


def test_chem_random_rates_are_2021s(lbd2021: Bundle) -> None:
    first, second = chem_recipe.rates_2021_random()
    assert first == lbd2021.chem.system("system_11").rates[:8]
    assert second == lbd2021.chem.system("system_12").rates[:8]


def test_chem_instance_draws_are_2021s_bit_for_bit(lbd2021: Bundle) -> None:
    track = lbd2021.chem
    for row in _rows(lbd2021, "chem/test_instances.csv"):
        system = track.systems[int(row["sysid"])]
        seed = item_seed(0, system.sysid, int(row["repetition"]), CHEM_INSTANCE)
        draw = chem_recipe.draw_instance(seed, system.corind[1])
        assert draw.noise_seed == int(row["noise_seed"])
        assert draw.x0.tolist() == [float(row[f"x0_{s}"]) for s in SPECIES]
        if draw.control is None:
            assert draw.random_target == float(row["target"])
            assert row["target_gen_U1"] == ""
        else:
            assert draw.control.tolist() == [float(row[f"target_gen_U{j}"]) for j in range(1, 9)]


def test_chem_simulated_targets_are_2021s(lbd2021: Bundle) -> None:
    """Rounded to the 6 decimals the scorer uses: all equal. Unrounded: equal to ~1e-12 (2021 ran
    with another BLAS kernel, which sums the RK45 stages in another order)."""
    track = lbd2021.chem
    rows = [r for r in _rows(lbd2021, "chem/test_instances.csv") if r["target_gen_U1"]]
    assert len(rows) == 500
    result = chem_recipe.simulate(
        track,
        np.array([[float(r[f"x0_{s}"]) for s in SPECIES] for r in rows]),
        np.array([track.systems[int(r["sysid"])].rates for r in rows]),
        np.array([[float(r[f"target_gen_U{j}"]) for j in range(1, 9)] for r in rows]),
    )
    y80 = result.observed[:, 0, -1]
    assert [round(float(y), 6) for y in y80] == [float(r["target"]) for r in rows]
    unrounded = np.array([float(r["target_unrounded"]) for r in rows])
    assert np.max(np.abs(y80 - unrounded) / np.abs(unrounded)) < 1e-11


def test_chem_training_data_is_2021s_to_every_printed_digit(lbd2021: Bundle) -> None:
    track = lbd2021.chem
    spec = lbd2021.json("chem/systems.json")
    confounding = np.array(spec["confounding_matrix_AA"])
    draws = [
        (system, r, chem_recipe.draw_training(item_seed(0, system.sysid, r, CHEM_TRAINING), system.corind[0], confounding))
        for system in track.systems
        for r in range(20)
    ]  # fmt: skip
    result = chem_recipe.simulate(
        track,
        np.array([d.x0 for _, _, d in draws]),
        np.array([s.rates for s, _, _ in draws]),
        np.array([d.control for _, _, d in draws]),
    )
    columns = ["Y", *(f"X{i}" for i in range(1, 15))]
    for (system, r, draw), coarse in zip(draws, result.coarse, strict=True):
        observed = chem_recipe.noisy(
            coarse[:, list(track.observation_mask)].T, draw.noise_seed, 0.1
        )
        shipped = _rows(lbd2021, f"chem/training_data/{system.name}_instance_{r:02d}.csv")
        assert [[f"{v:.6f}" for v in observed[:, k]] for k in range(20)] == [
            [row[c] for c in columns] for row in shipped
        ], f"{system.name} instance {r}"
        assert [f"{u:.6f}" for u in draw.control] == [shipped[0][f"U{j}"] for j in range(1, 9)]


def test_robo_ik_seeds_and_inverse_kinematics_are_2021s(lbd2021: Bundle) -> None:
    track = lbd2021.robo
    by_file = {t.file: t for t in track.trajectories}
    worst: dict[str, float] = {}
    for row in _rows(lbd2021, "robo/trajectories/initial_states.csv"):
        system = track.system(row["system"])
        seed = ik_seed(0, system.sysid, int(row["repetition"]))
        assert seed == int(row["ik_seed"])
        point = (float(row["target_x0"]), float(row["target_y0"]))
        state = inverse_kinematics(system, point, seed)
        off = float(np.max(np.abs(state - by_file[row["file"]].initial_state)))
        worst[system.kind] = max(worst.get(system.kind, 0.0), off)
    assert worst["Prismatic2"] == 0.0
    assert worst["Rotational2"] < 1e-13  # 2021's q1: the same angle by another formula
    # SPEC.md does not say how 2021 drew the first Rotational3 angle: ours is our own recipe
    assert worst["Rotational3"] > 0.1


def _subset(track, *, splines: bool, every: int) -> list[RoboTrajectory]:
    chosen = [t for t in track.trajectories if (t.repetition < 10) == splines]
    return chosen[::every]


def _as_printed(value: float) -> str:
    return f"{value:.8f}"


@pytest.mark.parametrize("every", [pytest.param(1, marks=pytest.mark.slow), 9])
def test_robo_oracle_baselines_of_non_spline_targets_are_2021s_to_8_digits(
    lbd2021: Bundle, every: int
) -> None:
    """The oracle of SPEC.md 2.11 as written (last target point repeated) gives the shipped ``lqr``
    baselines of the oracle-path and shape families to all 8 printed digits."""
    track = lbd2021.robo
    for trajectory in _subset(track, splines=False, every=every):
        run = oracle.track_target(track, trajectory)
        shipped = trajectory.baselines
        assert _as_printed(run.dev2(trajectory.target)) == _as_printed(shipped.lqr_dev2), (
            trajectory.file
        )
        assert _as_printed(run.ctrl2()) == _as_printed(shipped.lqr_ctrl2), trajectory.file


@pytest.mark.parametrize("every", [pytest.param(1, marks=pytest.mark.slow), 7])
def test_robo_zero_baselines_are_2021s_to_8_digits(lbd2021: Bundle, every: int) -> None:
    track = lbd2021.robo
    for trajectory in track.trajectories[::every]:
        zero = oracle.zero_input(track, trajectory)
        assert _as_printed(zero.dev2(trajectory.target)) == _as_printed(
            trajectory.baselines.zero_dev2
        ), trajectory.file


def _spline_continued(trajectory: RoboTrajectory, dt: float) -> np.ndarray:
    """2021's splines are cubic polynomials of t: the point at t = 2 + dt, from a cubic fit."""
    t = np.arange(len(trajectory.target)) * dt
    fit = np.polyfit(t, trajectory.target, 3)
    return np.array([np.polyval(fit[:, i], t[-1] + dt) for i in range(2)])


def _oracle_with_next_point(track, trajectory: RoboTrajectory, extra: np.ndarray) -> oracle.Run:
    robot = oracle.Oracle(track.system(trajectory.system))
    extended = np.vstack([trajectory.target, extra])
    positions, velocities = extended[1:-1], (extended[2:] - extended[:-2]) / oracle.REFERENCE_SPAN
    episode = Episode(track, trajectory)
    while not episode.done:
        k = episode.step
        episode.advance(robot.control(episode.joint_state(), positions[k], velocities[k]))
    result = episode.result()
    return oracle.Run(result.positions, np.empty((0, 0)), result.controls)


def test_robo_spline_baselines_were_made_with_the_spline_continued(lbd2021: Bundle) -> None:
    """SPEC.md 2.11 says the last target point is repeated; for 2021's splines (repetitions 0-8)
    that does not give the shipped baselines (off by more than 1%), the spline's own next point
    does (to 1e-4, the precision of a cubic fitted to 6-decimal points). An
    edition follows SPEC.md as written, so that every baseline is a function of shipped files."""
    track = lbd2021.robo
    dt = float(track.timegrid[1] - track.timegrid[0])
    repeated_off = 0.0
    for trajectory in _subset(track, splines=True, every=12):
        shipped = trajectory.baselines
        run = _oracle_with_next_point(track, trajectory, _spline_continued(trajectory, dt))
        assert math.isclose(
            run.dev2(trajectory.target), shipped.lqr_dev2, rel_tol=1e-4, abs_tol=1e-8
        ), trajectory.file
        assert math.isclose(run.ctrl2(), shipped.lqr_ctrl2, rel_tol=1e-4, abs_tol=1e-8), (
            trajectory.file
        )
        repeated = oracle.track_target(track, trajectory)
        repeated_off = max(repeated_off, abs(repeated.ctrl2() / shipped.lqr_ctrl2 - 1))
    assert repeated_off > 0.01


def _joint_state_from_observation(system: RoboSystem, obs: dict[str, float]) -> np.ndarray:
    """The joint state at rest behind an observation row (6 decimals)."""
    if system.kind == "Prismatic2":
        l1, l2 = system.lengths
        q = [obs["Y"] - l1, obs["X"] - l2]
    elif system.kind == "Rotational2":
        q1 = math.atan2(obs["Y1"], obs["X1"])
        q = [q1, math.atan2(obs["Y"] - obs["Y1"], obs["X"] - obs["X1"]) - q1]
    else:  # points from the end effector inwards: (X2, Y2) ends link 1, (X1, Y1) link 2
        chain = [(0.0, 0.0), (obs["X2"], obs["Y2"]), (obs["X1"], obs["Y1"]), (obs["X"], obs["Y"])]
        q = [math.atan2(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(chain)]
    return np.array([*q, *([0.0] * len(q))])


@pytest.mark.parametrize(
    "file",
    ["great-piquant-bumblebee_00.csv", "great-devious-beetle_03.csv", "talented-antique-butterfly_07.csv", "lush-proficient-bumblebee_11.csv"],
)  # fmt: skip
def test_robo_training_trajectories_are_the_oracle_driving_to_a_point(
    lbd2021: Bundle, file: str
) -> None:
    """A 2021 training file is the oracle (SPEC.md 2.11's law, reference velocity 0) driving the robot
    from its recorded start at rest to a fixed point: with the point recovered from the first
    control, every recorded control is reproduced to the printed digits."""
    track = lbd2021.robo
    rows = _rows(lbd2021, f"robo/training_trajectories/{file}")
    system = track.system(rows[0]["System"])
    p = system.control_dim
    first = {c: float(rows[0][c]) for c in system.observation_columns}
    recorded = np.array([[float(r[f"U{j}"]) for j in range(1, p + 1)] for r in rows[:-1]])
    state = _joint_state_from_observation(system, first)
    robot = oracle.Oracle(system)
    mass, bias, jacobian = robot._terms(state)
    force = 1000.0 * system.interface_matrix @ recorded[0]
    acceleration = np.linalg.lstsq(mass @ jacobian.T, force - bias, rcond=None)[0]
    point = np.array([first["X"], first["Y"]]) + acceleration / oracle.lqr_gain()[0, 0]
    run = oracle.drive_to_point(track, system, state, point, "replay")
    assert np.max(np.abs(run.controls - recorded)) < 2e-6
    shipped = np.array([[float(r[c]) for c in system.observation_columns] for r in rows])
    # the point is recovered from a 6-decimal control, so the path ends up to ~3e-5 m off
    assert np.max(np.abs(run.observations - shipped)) < 1e-4


def test_2021_systems_json_keys_are_all_generated(lbd2021: Bundle, edition7: Bundle) -> None:
    """An edition's systems.json files carry every key the 2021 ones do."""
    for rel in ("chem/systems.json", "robo/systems.json"):
        old, new = lbd2021.json(rel), edition7.json(rel)
        assert set(old) <= set(new), rel
        assert set(old["systems"][0]) <= set(new["systems"][0]), rel
    assert json.loads(edition7.data("robo/harness.json")) == lbd2021.json("robo/harness.json")

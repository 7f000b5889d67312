"""The image policy: the competition's names (bundles/lbd2021/robo/images.json), the organizer's
allowlist added to them, and what an unknown, invalid or unrunnable name gets."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from sandbox_testkit import zip_bytes

from sandbox.images import ImageAllowlist, ImagePolicy, ImportedImage, UnknownImages
from sandbox.submission import inspect_upload
from simulators.bundle import Bundle, BundleError, load_bundle, write_manifest
from simulators.errors import SubmissionError

COMPETITION = "docker.io/learningbydoingdocker/codalab-competition-docker:latest"
PYTHON_EXAMPLE = "docker.io/learningbydoingdocker/lbd2021-python-example:latest"
R_EXAMPLE = "docker.io/learningbydoingdocker/lbd2021-r-example:latest"
JULIA_EXAMPLE = "docker.io/learningbydoingdocker/lbd2021-julia-example:latest"
PRIZE_WINNER = "docker.io/cmpatino/robo-challenge:latest"


@pytest.fixture(scope="module")
def policy(bundle: Bundle) -> ImagePolicy:
    return ImagePolicy.combine(bundle.image_policy, None)


def upload_2021(name: str, start: str = "exec python3 -u controller.py\n") -> bytes:
    entry = "controller.R" if "Rscript" in start else "controller.py"
    return zip_bytes({"start.sh": start, "metadata": f"{name}\n", entry: "# code\n"})


@pytest.mark.parametrize(
    ("name", "runtime", "profile"),
    [
        (COMPETITION, "python", "2021"),
        (PYTHON_EXAMPLE, "python", "2021"),
        ("learningbydoingdocker/codalab-competition-docker", "python", "2021"),  # same, normalised
        (R_EXAMPLE, "r", "r"),
        ("python:3.8", "python", "2021"),
        ("r-base:4.1.0", "r", "r"),
    ],
)
def test_the_2021_names_get_their_profiles_without_a_warning(
    policy: ImagePolicy, name: str, runtime: str, profile: str
) -> None:
    resolved = policy.resolve(name, runtime)
    assert (resolved.profile, resolved.runtime, resolved.warning) == (profile, runtime, None)


def test_any_other_name_runs_on_the_2021_profile_with_a_visible_warning(
    policy: ImagePolicy,
) -> None:
    info = inspect_upload(upload_2021(PRIZE_WINNER), filename="winner.zip", policy=policy)
    assert info.profile == "2021"
    assert f"image {PRIZE_WINNER} is not available here; ran on lbd-runner:2021" in info.warnings


def test_an_unknown_name_with_an_r_controller_runs_on_the_r_profile(policy: ImagePolicy) -> None:
    info = inspect_upload(
        upload_2021("ourlab/r-controller:3", "exec Rscript controller.R\n"),
        filename="r.zip",
        policy=policy,
    )
    assert (info.profile, info.runtime, info.entry) == ("r", "r", "controller.R")
    assert "image ourlab/r-controller:3 is not available here; ran on lbd-runner:r" in info.warnings


def test_julia_is_refused_naming_the_runtime_and_the_way_to_import_one(policy: ImagePolicy) -> None:
    files = {
        "start.sh": "exec julia controller.jl\n",
        "metadata": JULIA_EXAMPLE,
        "controller.jl": "",
    }
    with pytest.raises(SubmissionError) as refused:
        inspect_upload(zip_bytes(files), filename="j.zip", policy=policy)
    error = refused.value
    assert error.rule == "runtime_unavailable"
    assert "Julia runtime" in error.message
    assert "not packaged in Debian 12" in error.message
    assert "lbd runner import IMAGE.tar --name julia" in error.message
    assert COMPETITION in error.details["accepted"]
    assert error.location.file == "metadata"


@pytest.mark.parametrize(
    ("name", "why"),
    [
        ("Docker.io/LearningByDoing/Image", "not a Docker image reference"),
        ("ourlab//robo", "not a Docker image reference"),
        ("ourlab/robo:", "not a Docker image reference"),
        ("-rf", "not a Docker image reference"),
        ("a" * 256, "256 characters; at most 255"),
        ("registry.example.com/" + "x" * 240 + ":latest", "characters; at most 255"),
    ],
)
def test_invalid_references_are_refused_listing_the_accepted_names(
    policy: ImagePolicy, name: str, why: str
) -> None:
    with pytest.raises(SubmissionError) as refused:
        inspect_upload(upload_2021(name), filename="s.zip", policy=policy)
    error = refused.value
    assert error.rule == "bad_image_name"
    assert why in error.message
    assert f"accepted: {COMPETITION}" in error.message
    assert "any other valid name runs on lbd-runner:2021" in error.message
    assert error.details["accepted"][:4] == [COMPETITION, PYTHON_EXAMPLE, R_EXAMPLE, JULIA_EXAMPLE]


def test_a_255_character_name_is_a_valid_one(policy: ImagePolicy) -> None:
    name = "registry.example.com/" + "x" * (255 - 21 - 7) + ":latest"
    assert len(name) == 255
    assert policy.resolve(name).profile == "2021"


def test_a_name_for_another_runtime_is_refused(policy: ImagePolicy) -> None:
    with pytest.raises(SubmissionError) as refused:
        inspect_upload(upload_2021(R_EXAMPLE), filename="s.zip", policy=policy)
    assert refused.value.rule == "runtime_mismatch"
    assert "runs R controllers (lbd-runner:r), but start.sh runs Python" in refused.value.message


def test_the_organizer_adds_names_and_can_refuse_unknown_ones(bundle: Bundle) -> None:
    organizer = ImageAllowlist.from_mapping(
        {"docker.io/cmpatino/*": "current"}, unknown=UnknownImages("refuse")
    )
    policy = ImagePolicy.combine(bundle.image_policy, organizer)
    resolved = policy.resolve(PRIZE_WINNER)
    assert (resolved.profile, resolved.warning) == ("current", None)
    assert policy.resolve(COMPETITION).profile == "2021"  # the competition's names stay
    with pytest.raises(SubmissionError) as refused:
        policy.resolve("someone/else:1")
    assert refused.value.rule == "unknown_image"
    assert "docker.io/cmpatino/*" in refused.value.message
    assert COMPETITION in refused.value.message


def test_an_imported_image_gives_julia_a_runtime(bundle: Bundle) -> None:
    julia = ImportedImage("julia", "sha256:" + "ab" * 32, "julia", {"PATH": "/opt/julia/bin:/bin"})
    organizer = ImageAllowlist.from_mapping({}, imported={"julia": julia})
    policy = ImagePolicy.combine(bundle.image_policy, organizer)
    resolved = policy.resolve(JULIA_EXAMPLE, "julia")
    assert (resolved.profile, resolved.warning) == ("julia", None)
    launch = policy.launch("julia")
    assert (launch.tag, launch.digest) == ("lbd-imported:julia", julia.digest)
    assert launch.interpreter.argv("controller.jl", ["x"]) == ["julia", "controller.jl", "x"]
    assert launch.environment == {"PATH": "/opt/julia/bin:/bin"}
    # an unknown name whose start.sh runs julia finds the imported runtime too
    assert policy.resolve("someone/julia:1", "julia").profile == "julia"


def test_the_allowlist_file_round_trips_an_import(tmp_path: Path) -> None:
    julia = ImportedImage("julia", "sha256:" + "cd" * 32, "julia", source="j.tar: julia:1.6")
    first = ImageAllowlist.from_mapping({"acme/*": "2021"})
    updated = first.with_import(julia, ["docker.io/learningbydoingdocker/lbd2021-julia-example:*"])
    path = tmp_path / "allow.json"
    path.write_text(json.dumps(updated.to_json()))
    again = ImageAllowlist.from_file(path)
    assert again == updated
    assert dict(again.entries)["docker.io/learningbydoingdocker/lbd2021-julia-example:*"] == "julia"
    with pytest.raises(ValueError, match="unknown runner profile"):
        ImageAllowlist.from_json({"images": {"x": "julia"}})  # not imported: not a profile


def test_a_broken_policy_file_is_a_broken_bundle(bundle: Bundle, tmp_path: Path) -> None:
    copy = tmp_path / "lbd2021"
    shutil.copytree(bundle.root, copy, ignore=shutil.ignore_patterns("training_trajectories"))
    (copy / "robo" / "images.json").write_text('{"images": {}, "unknown_images": {"action": "x"}}')
    write_manifest(copy)
    broken = load_bundle(copy)  # read lazily (a CHEM-only use never needs it), but
    with pytest.raises(BundleError, match=r"robo/images.json: 'unknown_images' must be"):
        broken.verify()  # lbd bundle verify, and the server's start, refuse it
    with pytest.raises(BundleError, match=r"robo/images.json: 'unknown_images' must be"):
        _ = load_bundle(copy).image_policy
    from simulators.bundle_verify import verify_bundle  # lbd bundle verify

    problems = [str(p) for p in verify_bundle(copy).problems]
    assert any("robo/images.json: 'unknown_images' must be" in p for p in problems), problems
    (copy / "robo" / "images.json").unlink()
    write_manifest(copy)
    assert load_bundle(copy).image_policy is None  # no policy: the built-in names, unknown refused


def _zip_folder(folder: Path, top: str) -> bytes:
    """The folder zipped the way a participant would: inside one top-level folder."""
    return zip_bytes({f"{top}/{p.name}": p.read_bytes() for p in sorted(folder.iterdir())})


@pytest.mark.parametrize(
    ("case", "warning"),
    [
        ("lbd2021_competition_image", None),
        ("lbd2021_python_example", None),
        ("own_image", f"image {PRIZE_WINNER} is not available here; ran on lbd-runner:2021"),
    ],
)
def test_unchanged_2021_zips_score_by_the_image_they_name(
    bundle: Bundle, tmp_path: Path, case: str, warning: str | None
) -> None:
    from sandbox_testkit import CORPUS

    from sandbox.evaluate import evaluate_robo

    path = tmp_path / "submission.zip"
    path.write_bytes(_zip_folder(CORPUS / case, "team"))
    files = [t.file for t in bundle.robo.trajectories_for("validation")][:1]
    ev = evaluate_robo(bundle, path, "validation", runner="local", jobs=1, trajectories=files)
    assert ev.verdict == "scored", ev.message
    assert ev.score == pytest.approx(100.0)
    assert (ev.provenance["submission"]["root"], ev.provenance["submission"]["profile"]) == (
        "team/",
        "2021",
    )
    image_warnings = [w for w in ev.warnings if "not available here" in w]
    assert image_warnings == ([warning] if warning else [])


def test_lbd_score_robo_takes_the_organizer_s_allowlist(tmp_path: Path) -> None:
    from click.testing import CliRunner
    from sandbox_testkit import CORPUS

    from server.cli.main import cli

    path = tmp_path / "winner.zip"
    path.write_bytes(_zip_folder(CORPUS / "own_image", "winner"))
    refusing = tmp_path / "allow.json"
    refusing.write_text(json.dumps({"unknown_images": {"action": "refuse"}}))
    result = CliRunner().invoke(
        cli, ["score", "robo", str(path), "--runner", "local", "--allowlist", str(refusing)]
    )
    assert result.exit_code == 2, result.output
    assert "unknown_image" in result.stderr
    assert f"'{PRIZE_WINNER}'" in result.stderr

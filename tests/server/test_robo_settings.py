"""The ROBO controller limits and the runner image allowlist as settings: the sandbox's defaults,
values above the sandbox's server caps lowered (with a warning naming the variable), nonsense and
unusable allowlist files refused at start by ``lbd serve`` and ``lbd worker`` (exit 2, naming the
variable), and the allowlist a process read being the one its embedded workers use."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from sandbox.images import ImageAllowlist, ImagePolicy
from sandbox.runners.base import SERVER_CAPS, ResourceLimits
from server.settings import ROBO_LIMIT_SETTINGS, Settings, SettingsError, load_settings
from simulators.bundle import default_bundle_path, load_bundle
from simulators.errors import SubmissionError

ROBO_VARIABLES = [f"LBD_{name.upper()}" for name in [*ROBO_LIMIT_SETTINGS, "runner_allowlist"]]


@pytest.fixture(autouse=True)
def _clean_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """What these tests configure comes from the test, not from the shell that runs it."""
    for variable in ROBO_VARIABLES:
        monkeypatch.delenv(variable, raising=False)


def _allowlist(tmp_path: Path, content: object, name: str = "allowlist.json") -> Path:
    path = tmp_path / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def test_defaults_are_the_sandbox_s() -> None:
    assert Settings().robo_limits() == ResourceLimits()
    assert Settings().robo_limit_warnings() == []


def test_the_environment_sets_each_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    values = {
        "LBD_ROBO_MEMORY_BYTES": "268435456",
        "LBD_ROBO_PIDS": "48",
        "LBD_ROBO_CPUS": "0.5",
        "LBD_ROBO_TMP_BYTES": "8388608",
        "LBD_ROBO_SHM_BYTES": "4194304",
    }
    for variable, value in values.items():
        monkeypatch.setenv(variable, value)
    limits = load_settings().robo_limits()
    assert (limits.memory_bytes, limits.pids, limits.cpus) == (268435456, 48, 0.5)
    assert (limits.tmp_bytes, limits.shm_bytes) == (8388608, 4194304)
    # the rest stay the sandbox's
    assert limits.open_files == ResourceLimits().open_files
    assert limits.workdir_extra_bytes == ResourceLimits().workdir_extra_bytes


@pytest.mark.parametrize("setting", list(ROBO_LIMIT_SETTINGS))
def test_a_value_above_the_server_cap_is_lowered_with_a_warning(setting: str) -> None:
    limit = ROBO_LIMIT_SETTINGS[setting]
    cap = getattr(SERVER_CAPS, limit)
    at_cap = Settings(**{setting: cap})
    assert getattr(at_cap.robo_limits(), limit) == cap
    assert at_cap.robo_limit_warnings() == []

    above = Settings(**{setting: cap * 4})
    assert getattr(above.robo_limits(), limit) == cap
    [warning] = above.robo_limit_warnings()
    assert warning.startswith(f"LBD_{setting.upper()}={cap * 4} is above the server cap {cap}")


@pytest.mark.parametrize("setting", list(ROBO_LIMIT_SETTINGS))
def test_each_limit_documents_its_server_cap(setting: str) -> None:
    cap = getattr(SERVER_CAPS, ROBO_LIMIT_SETTINGS[setting])
    description = Settings.model_fields[setting].description or ""
    assert f"server cap {cap} " in description, description


@pytest.mark.parametrize(
    ("variable", "value", "why"),
    [
        ("LBD_ROBO_MEMORY_BYTES", "0", "greater than or equal to 6291456"),
        ("LBD_ROBO_MEMORY_BYTES", "-1", "greater than or equal to 6291456"),
        ("LBD_ROBO_MEMORY_BYTES", "4194304", "greater than or equal to 6291456"),
        ("LBD_ROBO_MEMORY_BYTES", "1GiB", "valid integer"),
        ("LBD_ROBO_PIDS", "0", "greater than or equal to 1"),
        ("LBD_ROBO_CPUS", "0", "greater than or equal to 0.1"),
        ("LBD_ROBO_CPUS", "0.05", "greater than or equal to 0.1"),
        ("LBD_ROBO_CPUS", "nan", "finite number"),
        ("LBD_ROBO_CPUS", "inf", "finite number"),
        ("LBD_ROBO_TMP_BYTES", "0", "greater than or equal to 1"),
        ("LBD_ROBO_SHM_BYTES", "-5", "greater than or equal to 1"),
    ],
)
def test_nonsense_is_refused_naming_the_variable(
    monkeypatch: pytest.MonkeyPatch, variable: str, value: str, why: str
) -> None:
    monkeypatch.setenv(variable, value)
    with pytest.raises(SettingsError) as refused:
        load_settings()
    [line] = str(refused.value).splitlines()
    assert line.startswith(f"{variable}='{value}': ")
    assert why in line


def test_every_refused_value_is_listed_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LBD_ROBO_PIDS", "0")
    monkeypatch.setenv("LBD_ROBO_TMP_BYTES", "0")
    monkeypatch.setenv("LBD_RUNNER_ALLOWLIST", "/nonexistent/allowlist.json")
    with pytest.raises(SettingsError) as refused:
        load_settings()
    named = sorted(line.split("=", 1)[0] for line in str(refused.value).splitlines())
    assert named == ["LBD_ROBO_PIDS", "LBD_ROBO_TMP_BYTES", "LBD_RUNNER_ALLOWLIST"]


def _profile(allowlist: ImageAllowlist, name: str | None, *, competition: bool = True) -> str:
    """The profile ``name`` gets under ``allowlist`` added to the 2021 competition's policy."""
    policy = load_bundle(default_bundle_path()).image_policy if competition else None
    return ImagePolicy.combine(policy, allowlist).resolve(name).profile


def test_an_allowlist_file_adds_names_to_the_competition_s(tmp_path: Path) -> None:
    path = _allowlist(
        tmp_path,
        {
            "images": {"acme/robo:1": "current", "acme/old:*": "2021"},
            "default_profile": "2021",
            "unknown_images": {"action": "refuse"},
        },
    )
    allowlist = load_settings(runner_allowlist=path).image_allowlist()
    assert _profile(allowlist, "acme/robo:1") == "current"
    assert _profile(allowlist, "docker.io/acme/old:3") == "2021"
    assert _profile(allowlist, None) == "2021"  # no metadata: the file's default profile
    assert _profile(allowlist, "python:3.11") == "current"  # the built-in names stay
    lbd2021 = "docker.io/learningbydoingdocker/lbd2021-r-example:latest"
    assert (
        ImagePolicy.combine(load_bundle(default_bundle_path()).image_policy, allowlist)
        .resolve(lbd2021, "r")
        .profile
        == "r"
    )  # and the competition's
    with pytest.raises(SubmissionError) as unknown:
        _profile(allowlist, "someone/else:2")  # the file refuses what no list names
    assert unknown.value.rule == "unknown_image"


def test_unset_is_the_competition_s_policy_alone() -> None:
    allowlist = Settings().image_allowlist()
    assert allowlist == ImageAllowlist.default()
    assert _profile(allowlist, "python:3.8-slim") == "2021"
    assert _profile(allowlist, "acme/robo:1") == "2021"  # lbd2021: unknown names run on 2021
    with pytest.raises(SubmissionError) as unknown:  # a bundle without a policy refuses them
        _profile(allowlist, "acme/robo:1", competition=False)
    assert "'acme/robo:1'" in unknown.value.message


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (None, "cannot read the file (No such file or directory)"),
        ('{"images": {"acme/robo:1": "current"', "not JSON (line 1"),
        ([1, 2], "expected a JSON object"),
        ({"unknown_images": {"action": "maybe"}}, "'unknown_images' must be an object whose"),
        (
            {"imported": {"julia": {"digest": "md5:x", "runtime": "julia"}}},
            "'digest' must be sha256:...",
        ),
        ({"images": {"acme/robo:1": "curent"}}, "unknown runner profile 'curent'"),
        ({"images": {}, "default_profile": "py38"}, "unknown runner profile 'py38'"),
        ({"images": {}, "default_profle": "2021"}, "unknown key(s) ['default_profle']"),
    ],
)
def test_a_missing_or_broken_allowlist_file_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, content: object, why: str
) -> None:
    path = tmp_path / "missing.json" if content is None else _allowlist(tmp_path, content)
    monkeypatch.setenv("LBD_RUNNER_ALLOWLIST", str(path))
    with pytest.raises(SettingsError) as refused:
        load_settings()
    [line] = str(refused.value).splitlines()
    assert line.startswith(f"LBD_RUNNER_ALLOWLIST='{path}': "), line
    assert why in line


def test_embedded_workers_get_the_allowlist_read_at_start(tmp_path: Path) -> None:
    """``lbd serve`` hands its settings to its worker processes as JSON: they get the same list."""
    path = _allowlist(tmp_path, {"images": {"acme/robo:1": "2021"}})
    settings = load_settings(runner_allowlist=path)
    again = Settings.model_validate_json(settings.model_dump_json())
    assert again.image_allowlist() == settings.image_allowlist()
    assert _profile(again.image_allowlist(), "acme/robo:1", competition=False) == "2021"


def test_the_allowlist_is_read_once(tmp_path: Path) -> None:
    """Uploads and evaluations of one process use what the file held at start."""
    path = _allowlist(tmp_path, {"images": {"acme/robo:1": "current"}})
    settings = load_settings(runner_allowlist=path)
    path.write_text("broken")
    assert _profile(settings.image_allowlist(), "acme/robo:1", competition=False) == "current"


def _invoke(command: str, env: dict[str, str]) -> tuple[int, str]:
    from server.cli.main import cli

    result = CliRunner().invoke(cli, [command], env=env, catch_exceptions=False)
    return result.exit_code, result.stderr


@pytest.mark.parametrize("command", ["serve", "worker"])
def test_serve_and_worker_refuse_to_start_naming_the_variables(
    command: str, tmp_path: Path
) -> None:
    missing = tmp_path / "nowhere.json"
    code, err = _invoke(
        command,
        {
            "LBD_DATA_DIR": str(tmp_path / "data"),
            "LBD_ROBO_CPUS": "0",
            "LBD_RUNNER_ALLOWLIST": str(missing),
        },
    )
    assert code == 2, err
    assert f"lbd {command}: refusing to start" in err
    assert "LBD_ROBO_CPUS='0': Input should be greater than or equal to 0.1" in err
    assert f"LBD_RUNNER_ALLOWLIST='{missing}': cannot read the file" in err
    assert not (tmp_path / "data").exists()  # nothing was started or created


def test_worker_warns_at_start_about_a_capped_limit(tmp_path: Path) -> None:
    empty = tmp_path / "empty.sqlite3"  # no schema: the worker stops right after its checks
    code, err = _invoke(
        "worker",
        {
            "LBD_DATABASE_URL": f"sqlite:///{empty}",
            "LBD_DATA_DIR": str(tmp_path / "data"),
            "LBD_ROBO_MEMORY_BYTES": str(16 << 30),
        },
    )
    assert (
        f"WARNING: LBD_ROBO_MEMORY_BYTES={16 << 30} is above the server cap "
        f"{SERVER_CAPS.memory_bytes}: ROBO controllers run with {SERVER_CAPS.memory_bytes}"
    ) in err
    assert code == 2, err  # then the schema check, as before
    assert "lbd admin migrate" in err

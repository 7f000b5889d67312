"""`lbd images`: content hashes, the skip-if-built decision, the wheel lock, recipe syntax.

The decision tests run the real CLI against a stand-in ``docker`` executable (a script that
answers ``image ls`` from a file and records every call), so they check what lbd asks the engine
and whether it runs a recipe, without needing one. Building for real is in
test_deploy_images_run.py (marker ``docker``).
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner
from deploy_support import REPO

from server.cli import images
from server.stack_images import docker_build, recipes

STAND_IN_DOCKER = """#!/bin/sh
echo "$*" >> "{calls}"
case "$1 $2" in
  "image ls") cat "{answer}" ;;
esac
exit 0
"""


def _tree(root: Path, files: dict[str, str]) -> Path:
    for name, content in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(content)
    return root


def test_hash_depends_on_content_paths_and_exec_bits(tmp_path: Path) -> None:
    root = _tree(tmp_path, {"a/x.py": "1", "a/y.txt": "2", "b.sh": "echo"})
    files = recipes._listed_files(root, ["a", "b.sh"])
    assert files == ["a/x.py", "a/y.txt", "b.sh"]
    first = recipes.recipe_hash(root, files)
    assert recipes.recipe_hash(root, files) == first
    (root / "a/x.py").write_text("2")
    changed = recipes.recipe_hash(root, files)
    assert changed != first
    (root / "b.sh").chmod((root / "b.sh").stat().st_mode | stat.S_IXUSR)
    assert recipes.recipe_hash(root, files) != changed
    (root / "a/x.py").rename(root / "a/z.py")
    assert recipes.recipe_hash(root, recipes._listed_files(root, ["a", "b.sh"])) != changed


def test_caches_and_bytecode_are_not_inputs(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {"pkg/m.py": "x", "pkg/__pycache__/m.cpython-311.pyc": "b", "pkg/n.pyc": "b"},
    )
    assert recipes._listed_files(root, ["pkg"]) == ["pkg/m.py"]


def test_app_inputs_cover_sources_bundles_and_pins() -> None:
    files = recipes.recipe_files(REPO, recipes.RECIPES["app"])
    assert "requirements/runtime.txt" in files
    assert "deploy/offline/common.sh" in files
    assert "bundles/lbd2021/MANIFEST.sha256" in files
    assert "server/cli/images.py" in files
    assert "pyproject.toml" in files
    assert not [f for f in files if f.endswith(".pyc") or "__pycache__" in f]
    pg = recipes.recipe_files(REPO, recipes.RECIPES["postgres"])
    assert "deploy/entrypoints/postgres-entrypoint.sh" in pg
    assert not [f for f in pg if f.startswith("server/")]


def test_missing_recipe_input_is_an_error_naming_it(tmp_path: Path) -> None:
    recipe = recipes.Recipe("x", "deploy/offline/x.sh", ("deploy/offline/x.sh", "nope.txt"))
    _tree(tmp_path, {"deploy/offline/common.sh": "", "deploy/offline/x.sh": ""})
    with pytest.raises(recipes.ImageBuildError, match=r"recipe x: missing inputs nope\.txt"):
        recipes.recipe_files(tmp_path, recipe)


def test_source_tree_exports_a_commit_without_working_tree_edits(tmp_path: Path) -> None:
    repo = _tree(tmp_path / "repo", {"deploy/offline/common.sh": "v1\n", "server/x.py": "1\n"})
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    (repo / "deploy/offline/common.sh").chmod(0o755)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "c"], check=True)
    (repo / "server/x.py").write_text("edited\n")
    (repo / "server/new.py").write_text("untracked\n")
    with recipes.source_tree(repo, "HEAD") as exported:
        assert (exported / "server/x.py").read_text() == "1\n"
        assert not (exported / "server/new.py").exists()
        assert os.access(exported / "deploy/offline/common.sh", os.X_OK)
        files = recipes._listed_files(exported, ["server", "deploy"])
        assert files == ["deploy/offline/common.sh", "server/x.py"]
    with recipes.source_tree(repo, None) as same:
        assert same == repo
    with (
        pytest.raises(recipes.ImageBuildError, match="cannot export nope"),
        recipes.source_tree(repo, "nope"),
    ):
        pass


def _stand_in(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, answer: str) -> Path:
    calls, answer_file = tmp_path / "calls.txt", tmp_path / "answer.txt"
    calls.write_text("")
    answer_file.write_text(answer)
    docker = tmp_path / "docker"
    docker.write_text(STAND_IN_DOCKER.format(calls=calls, answer=answer_file))
    docker.chmod(0o755)
    monkeypatch.setenv("DOCKER", str(docker))
    return calls


def test_build_is_skipped_when_an_image_has_the_hash(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = _stand_in(tmp_path, monkeypatch, "sha256:feed\n")
    result = CliRunner().invoke(images.images, ["build", "redis", "--json"])
    assert result.exit_code == 0, result.output
    state = json.loads(result.output)
    recipe_hash = recipes.recipe_hash(REPO, recipes.recipe_files(REPO, recipes.RECIPES["redis"]))
    assert state["recipe_hash"] == recipe_hash
    assert state["built"] is False
    assert state["image_id"] == "sha256:feed"
    lines = calls.read_text().splitlines()
    assert f"label={recipes.HASH_LABEL}={recipe_hash}" in lines[0]
    assert lines[1:3] == [
        f"tag sha256:feed lbd-eval/redis:{recipe_hash[:12]}",
        "tag sha256:feed lbd-eval/redis:latest",
    ]
    assert not [line for line in lines if line.startswith("rmi")]


def test_prune_keeps_latest_and_the_newest_hash_tags(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rows = [
        "latest sha256:c 2026-01-03 10:00:00 +0000 UTC",
        "cccccccccccc sha256:c 2026-01-03 10:00:00 +0000 UTC",
        "bbbbbbbbbbbb sha256:b 2026-01-02 10:00:00 +0000 UTC",
        "aaaaaaaaaaaa sha256:a 2026-01-01 10:00:00 +0000 UTC",
        "999999999999 sha256:9 2025-12-31 10:00:00 +0000 UTC",
        "handmade sha256:h 2025-01-01 10:00:00 +0000 UTC",
    ]
    calls = _stand_in(tmp_path, monkeypatch, "\n".join(rows) + "\n")
    removed = docker_build.prune(recipes.RECIPES["app"], keep=2)
    assert removed == ["lbd-eval/app:aaaaaaaaaaaa", "lbd-eval/app:999999999999"]
    rmi = [line for line in calls.read_text().splitlines() if line.startswith("rmi")]
    assert rmi == ["rmi lbd-eval/app:aaaaaaaaaaaa", "rmi lbd-eval/app:999999999999"]


def test_status_reports_a_missing_image_and_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _stand_in(tmp_path, monkeypatch, "")
    result = CliRunner().invoke(images.images, ["status", "postgres", "--json"])
    assert result.exit_code == 1
    assert json.loads(result.output)["image_id"] is None


def test_unknown_image_name_is_rejected() -> None:
    result = CliRunner().invoke(images.images, ["build", "mysql"])
    assert result.exit_code == 2
    assert "unknown image mysql" in result.output


def test_failed_recipe_reports_its_log_tail(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _stand_in(tmp_path, monkeypatch, "")
    root = _tree(
        tmp_path / "repo",
        {"deploy/offline/common.sh": "", "deploy/offline/bad.sh": "echo broken step; exit 3\n"},
    )
    recipe = recipes.Recipe("bad", "deploy/offline/bad.sh", ("deploy/offline/bad.sh",))
    with pytest.raises(recipes.ImageBuildError, match=r"failed \(exit 3\)[\s\S]*broken step"):
        docker_build.build(root, recipe)


# -- recipe syntax --------------------------------------------------------------------------------

DOCKERFILE_INSTRUCTIONS = {
    "FROM", "RUN", "CMD", "LABEL", "EXPOSE", "ENV", "ADD", "COPY", "ENTRYPOINT", "VOLUME",
    "USER", "WORKDIR", "ARG", "ONBUILD", "STOPSIGNAL", "HEALTHCHECK", "SHELL",
}  # fmt: skip


def dockerfile_problems(path: Path, context: Path) -> list[str]:
    """What the Dockerfile reference forbids and a registry-less machine can still check."""
    problems: list[str] = []
    logical: list[tuple[int, str]] = []
    pending, start = "", 0
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        if not pending and (not raw.strip() or raw.lstrip().startswith("#")):
            continue
        if not pending:
            start = number
        if raw.rstrip().endswith("\\"):
            pending += raw.rstrip()[:-1] + " "
            continue
        logical.append((start, pending + raw))
        pending = ""
    if pending:
        problems.append(f"line {start}: continuation runs past the end of the file")
    seen_from = False
    for number, line in logical:
        keyword, _, args = line.strip().partition(" ")
        keyword = keyword.upper()
        if keyword not in DOCKERFILE_INSTRUCTIONS:
            problems.append(f"line {number}: unknown instruction {keyword}")
            continue
        if not seen_from and keyword not in {"FROM", "ARG"}:
            problems.append(f"line {number}: {keyword} before FROM")
        seen_from |= keyword == "FROM"
        if keyword in {"CMD", "ENTRYPOINT"} and args.strip().startswith("["):
            try:
                json.loads(args)
            except json.JSONDecodeError as exc:
                problems.append(f"line {number}: {keyword} exec form is not JSON ({exc})")
        if keyword in {"COPY", "ADD"}:
            sources = [a for a in args.split()[:-1] if not a.startswith("--")]
            problems += [
                f"line {number}: COPY source {s} is not in the build context"
                for s in sources
                if not (context / s).exists()
            ]
        if keyword == "ENV" and "=" not in args:
            problems.append(f"line {number}: ENV without key=value")
    return problems


@pytest.mark.parametrize(
    "dockerfile", sorted((REPO / "deploy/registry").glob("*.Dockerfile")), ids=lambda p: p.name
)
def test_registry_dockerfiles_are_well_formed(dockerfile: Path) -> None:
    assert dockerfile_problems(dockerfile, REPO) == []


def test_dockerfile_checker_finds_mistakes(tmp_path: Path) -> None:
    bad = tmp_path / "bad.Dockerfile"
    bad.write_text('RUN true\nFROM x\nCOPPY a b\nCMD ["a",]\nCOPY missing /x\nRUN a \\\n')
    problems = dockerfile_problems(bad, tmp_path)
    assert [p.split(":")[0] for p in problems] == [
        "line 6",
        "line 1",
        "line 3",
        "line 4",
        "line 5",
    ]


@pytest.mark.parametrize(
    "script",
    sorted((REPO / "deploy").rglob("*.sh")),
    ids=lambda p: str(p.relative_to(REPO / "deploy")),
)
def test_shell_scripts_parse(script: Path) -> None:
    shell = "dash" if script.parent.name == "entrypoints" and shutil.which("dash") else "bash"
    proc = subprocess.run([shell, "-n", str(script)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr

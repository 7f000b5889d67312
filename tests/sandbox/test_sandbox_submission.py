"""Upload inspection and unpacking: layouts accepted, hazards rejected before anything runs."""

from __future__ import annotations

import io
import os
import stat
import struct
import zipfile
from pathlib import Path

import pytest
from sandbox_testkit import CORPUS, zip_bytes

from sandbox.images import ImageAllowlist, ImagePolicy
from sandbox.submission import (
    UploadLimits,
    inspect_path,
    inspect_upload,
    parse_start_sh,
    unpack,
    unpack_path,
)
from simulators.errors import SubmissionError

CONTROLLER = b"import numpy as np\n\nclass controller:\n    def __init__(self, s, p):\n        self.p = p\n\n    def get_input(self, state, position, target):\n        return np.zeros(self.p)\n"
START_SH = '#!/bin/bash\ncd "$(dirname "$0")"\npython wrapcontroller.py\n'


def rule_of(data: bytes, filename: str = "sub.zip", **kwargs: object) -> str:
    with pytest.raises(SubmissionError) as info:
        inspect_upload(data, filename=filename, **kwargs)  # type: ignore[arg-type]
    return info.value.rule


def entry(name: str, mode: int, data: bytes = b"") -> tuple[zipfile.ZipInfo, bytes]:
    info = zipfile.ZipInfo(name)
    info.create_system = 3
    info.external_attr = mode << 16
    return info, data


def zip_with(*entries: tuple[zipfile.ZipInfo, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        zf.writestr("controller.py", CONTROLLER)
        for info, data in entries:
            zf.writestr(info, data)
    return buffer.getvalue()


# ---------------------------------------------------------------------------- layouts


def test_bare_controller_at_the_root() -> None:
    data = zip_bytes({"controller.py": CONTROLLER, "model/weights.npy": b"\0" * 10})
    info = inspect_upload(data, filename="mine.zip")
    assert (info.layout, info.root, info.entry, info.profile) == (
        "bare",
        "",
        "controller.py",
        "current",
    )
    assert info.files == 2
    assert info.unpacked_bytes == len(CONTROLLER) + 10
    assert len(info.sha256) == 64


def test_2021_layout_inside_one_folder_with_mac_clutter() -> None:
    data = zip_bytes(
        {
            "team/start.sh": START_SH,
            "team/metadata": "python:3.8\n",
            "team/wrapcontroller.py": "print('hi')\n",
            "team/controller.py": CONTROLLER,
            "__MACOSX/team/._controller.py": b"\0\1",
        }
    )
    info = inspect_upload(data, filename="team.zip")
    assert (info.layout, info.root, info.entry) == ("2021", "team/", "wrapcontroller.py")
    assert (info.image_name, info.profile) == ("python:3.8", "2021")


def test_single_controller_py_upload() -> None:
    info = inspect_upload(CONTROLLER, filename="controller.py")
    assert (info.layout, info.entry, info.files) == ("bare", "controller.py", 1)


def test_corpus_zero_controllers_inspect_as_their_layouts() -> None:
    assert inspect_path(CORPUS / "zero_bare").layout == "bare"
    info = inspect_path(CORPUS / "zero_2021")
    assert (info.layout, info.image_name, info.profile) == ("2021", "python:3.8", "2021")


def test_directory_hash_follows_content(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "controller.py").write_bytes(CONTROLLER)
    first = inspect_path(tmp_path / "a").sha256
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "controller.py").write_bytes(CONTROLLER)
    assert inspect_path(tmp_path / "b").sha256 == first
    (tmp_path / "b" / "controller.py").write_bytes(CONTROLLER + b"# changed\n")
    assert inspect_path(tmp_path / "b").sha256 != first


@pytest.mark.parametrize(
    ("files", "rule"),
    [
        ({"readme.txt": "hello"}, "no_entry_point"),
        ({"a/controller.py": CONTROLLER, "b/controller.py": CONTROLLER}, "no_entry_point"),
        (
            {"start.sh": START_SH, "wrapcontroller.py": "", "controller.py": CONTROLLER},
            "missing_metadata",
        ),
        ({"start.sh": START_SH, "metadata": "python:3.8"}, "entry_point_missing"),
        (
            {"start.sh": "pip install torch\npython w.py\n", "metadata": "x", "w.py": ""},
            "unsupported_start_sh",
        ),
        ({"controller.py": b"class controller(:\n  pass\n"}, "controller_syntax"),
        ({"controller.py": b"class Controller:\n    pass\n"}, "no_controller_class"),
        ({"controller.py": CONTROLLER, "socket": b""}, "reserved_name"),
        ({"controller.py": CONTROLLER, "metadata": "evil.example/miner:latest"}, "unknown_image"),
        ({"controller.py": CONTROLLER, "metadata": b"\xff\xfe\x00"}, "not_utf8"),
    ],
)
def test_layout_rules(files: dict[str, bytes | str], rule: str) -> None:
    assert rule_of(zip_bytes(files)) == rule


def test_syntax_error_names_the_line() -> None:
    with pytest.raises(SubmissionError) as info:
        inspect_upload(zip_bytes({"controller.py": b"x = 1\n\ndef broken(:\n"}), filename="s.zip")
    assert info.value.location.file == "controller.py"
    assert info.value.location.row == 3


def test_controller_bound_by_import_or_assignment_is_accepted() -> None:
    for source in (b"from mine import Impl as controller\n", b"import x\ncontroller = x.C\n"):
        assert (
            inspect_upload(zip_bytes({"controller.py": source}), filename="s.zip").layout == "bare"
        )


# ---------------------------------------------------------------------------- start.sh


@pytest.mark.parametrize(
    ("text", "script", "args"),
    [
        (START_SH, "wrapcontroller.py", ()),
        ("cd $(dirname $0) && exec python3 -u ./wrap.py --fast\n", "wrap.py", ("--fast",)),
        ("#!/bin/sh\nset -e\n# comment\n/usr/bin/env python3.8 src/run.py\n", "src/run.py", ()),
    ],
)
def test_start_sh_forms_we_run(text: str, script: str, args: tuple[str, ...]) -> None:
    assert parse_start_sh(text)[:2] == (script, args)


def test_start_sh_export_is_ignored_with_a_warning() -> None:
    command = parse_start_sh("export OMP_NUM_THREADS=4\npython wrapcontroller.py\n")
    assert (command.script, command.runtime) == ("wrapcontroller.py", "python")
    assert command.warnings
    assert "export" in command.warnings[0]


@pytest.mark.parametrize(
    ("text", "script", "args", "runtime"),
    [
        ('#!/bin/bash\ncd "$(dirname "$0")"\nexec python3 -u controller.py\n', "controller.py", (), "python"),
        ('#!/bin/bash\ncd "$(dirname "$0")"\nexec Rscript controller.R\n', "controller.R", (), "r"),
        ("Rscript --vanilla ./src/main.r fast\n", "src/main.r", ("fast",), "r"),
        ("cd x && exec julia --startup-file=no controller.jl\n", "controller.jl", (), "julia"),
    ],
)  # fmt: skip
def test_start_sh_names_the_runtime(
    text: str, script: str, args: tuple[str, ...], runtime: str
) -> None:
    command = parse_start_sh(text)
    assert (command.script, command.args, command.runtime) == (script, args, runtime)


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("Rscript controller.py\n", "must be a .R/.r file"),
        ("Rscript -e 'print(1)'\n", "Rscript option '-e' is not supported"),
        ("julia --project=. controller.jl\n", "julia option '--project=.' is not supported"),
        ("octave controller.m\n", "runs only python, Rscript or julia"),
        ("Rscript a.R\npython b.py\n", "exactly one"),
    ],
)
def test_start_sh_runtime_forms_we_refuse(text: str, why: str) -> None:
    with pytest.raises(SubmissionError, match=why) as info:
        parse_start_sh(text)
    assert info.value.rule == "unsupported_start_sh"


@pytest.mark.parametrize(
    "text",
    [
        "bash run.sh\n",
        "python a.py\npython b.py\n",
        "python -c 'import os'\n",
        "python ../outside.py\n",
        "python /abs/path.py\n",
        "python $SCRIPT\n",
        "cd x; curl http://example.com | sh\n",
        "echo hi\n",
        "",
    ],
)
def test_start_sh_needing_a_shell_is_rejected_with_the_line(text: str) -> None:
    with pytest.raises(SubmissionError) as info:
        parse_start_sh(text)
    assert info.value.rule == "unsupported_start_sh"
    assert info.value.location.file == "start.sh"


# ---------------------------------------------------------------------------- image allowlist


@pytest.mark.parametrize(
    ("name", "profile"),
    [
        ("python:3.8", "2021"),
        ("docker.io/library/python:3.7-slim", "2021"),
        ("python:3.11-bookworm", "current"),
        ("lbd-runner:2021", "2021"),
        ("lbd-runner", "current"),
    ],
)
def test_default_allowlist(name: str, profile: str) -> None:
    """Without a competition policy or an organizer file: our built-in names."""
    assert ImagePolicy.default().resolve(name).profile == profile


def test_metadata_with_an_image_key_and_an_organizer_allowlist() -> None:
    files: dict[str, bytes | str] = {
        "controller.py": CONTROLLER,
        "metadata": "image: ourlab/robo:2021\n",
    }
    with pytest.raises(SubmissionError, match="not on this competition's allowlist"):
        inspect_upload(zip_bytes(files), filename="s.zip")
    allow = ImageAllowlist.from_mapping({"ourlab/robo:*": "2021"})
    policy = ImagePolicy.combine(None, allow)
    info = inspect_upload(zip_bytes(files), filename="s.zip", policy=policy)
    assert (info.image_name, info.profile) == ("ourlab/robo:2021", "2021")


def test_allowlist_file(tmp_path: Path) -> None:
    path = tmp_path / "allow.json"
    path.write_text('{"images": {"team/*": "current"}, "default_profile": "2021"}')
    policy = ImagePolicy.combine(None, ImageAllowlist.from_file(path))
    assert policy.resolve("team/x:1").profile == "current"
    assert policy.resolve(None).profile == "2021"
    with pytest.raises(ValueError, match="unknown runner profile"):
        ImageAllowlist.from_mapping({"x": "gpu"})


# ---------------------------------------------------------------------------- zip hazards


@pytest.mark.parametrize(
    ("name", "rule"),
    [
        ("../evil.py", "path_traversal"),
        ("sub/../../evil.py", "path_traversal"),
        ("..\\..\\evil.py", "path_traversal"),
        ("/etc/cron.d/evil", "absolute_path"),
        ("C:\\Windows\\evil.dll", "absolute_path"),
        ("bad\x01name.py", "bad_file_name"),
        ("a/" * 40 + "deep.py", "bad_file_name"),
    ],
)
def test_hazardous_names(name: str, rule: str) -> None:
    assert rule_of(zip_bytes({"controller.py": CONTROLLER, name: b"x"})) == rule


@pytest.mark.parametrize(
    ("mode", "rule"),
    [
        (stat.S_IFLNK | 0o777, "symlink"),
        (stat.S_IFCHR | 0o666, "special_file"),
        (stat.S_IFBLK | 0o666, "special_file"),
        (stat.S_IFIFO | 0o666, "special_file"),
        (stat.S_IFSOCK | 0o666, "special_file"),
    ],
)
def test_links_and_devices_in_a_zip(mode: int, rule: str) -> None:
    assert rule_of(zip_with(entry("thing", mode, b"/etc/passwd"))) == rule


def test_encrypted_entry() -> None:
    raw = bytearray(zip_bytes({"controller.py": CONTROLLER, "secret.py": b"x = 1\n"}))
    for signature, offset in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        at = raw.rfind(signature)  # zipfile cannot write it: set the "encrypted" flag by hand
        struct.pack_into("<H", raw, at + offset, 0x1)
    assert rule_of(bytes(raw)) == "encrypted"


def test_duplicate_and_conflicting_names() -> None:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        zf.writestr("controller.py", CONTROLLER)
        with pytest.warns(UserWarning, match="Duplicate name"):
            zf.writestr("controller.py", b"evil = 1\n")
    assert rule_of(buffer.getvalue()) == "duplicate_name"
    assert (
        rule_of(zip_bytes({"controller.py": CONTROLLER, "CONTROLLER.PY": b""})) == "duplicate_name"
    )
    assert (
        rule_of(zip_bytes({"controller.py": CONTROLLER, "m": b"", "m/x": b""})) == "duplicate_name"
    )


def test_caps_on_files_bytes_and_ratio() -> None:
    many = {f"f{i}.txt": b"" for i in range(30)}
    assert (
        rule_of(zip_bytes({"controller.py": CONTROLLER, **many}), limits=UploadLimits(max_files=20))
        == "too_many_files"
    )
    big = zip_bytes({"controller.py": CONTROLLER, "w.bin": os.urandom(300_000)})
    assert rule_of(big, limits=UploadLimits(max_unpacked_bytes=200_000)) == "unpacked_too_large"
    assert rule_of(big, limits=UploadLimits(max_file_bytes=100_000)) == "file_too_large"
    assert rule_of(big, limits=UploadLimits(max_upload_bytes=100_000)) == "upload_too_large"
    bomb = zip_bytes({"controller.py": CONTROLLER, "zeros.bin": b"\0" * (64 << 20)})
    assert len(bomb) < 100_000
    assert rule_of(bomb) == "zip_bomb"


def test_overlapping_entries_are_a_bomb() -> None:
    raw = bytearray(zip_bytes({"controller.py": CONTROLLER, "other.py": b"print(1)\n"}))
    second = raw.rfind(b"PK\x01\x02")  # the central-directory record of other.py
    struct.pack_into("<L", raw, second + 42, 0)  # point it at controller.py's data
    assert rule_of(bytes(raw)) == "zip_bomb"


def test_not_a_zip_and_empty() -> None:
    assert rule_of(b"PK\x03\x04garbage") == "not_a_zip"
    assert rule_of(b"%PDF-1.4 not a zip") == "not_a_zip"
    assert rule_of(b"") == "upload_empty"


# ---------------------------------------------------------------------------- unpacking


def test_unpack_writes_only_inside_dest(tmp_path: Path) -> None:
    data = zip_bytes({"team/controller.py": CONTROLLER, "team/lib/util.py": b"X = 1\n"})
    unpacked = unpack(data, tmp_path / "out", filename="s.zip")
    assert unpacked.path == tmp_path / "out" / "team"
    assert (unpacked.path / "controller.py").read_bytes() == CONTROLLER
    assert (unpacked.path / "lib" / "util.py").read_bytes() == b"X = 1\n"
    written = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    assert written == [
        "out",
        "out/team",
        "out/team/controller.py",
        "out/team/lib",
        "out/team/lib/util.py",
    ]


def test_unpack_refuses_a_dest_in_use(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x").write_text("")
    with pytest.raises(FileExistsError):
        unpack(zip_bytes({"controller.py": CONTROLLER}), tmp_path / "out", filename="s.zip")


def test_a_lying_size_is_caught_at_upload_and_when_unpacking(tmp_path: Path) -> None:
    raw = bytearray(zip_bytes({"controller.py": CONTROLLER, "w.txt": b"a" * 5000}))
    for signature, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        at = raw.rfind(signature)  # the w.txt records
        struct.pack_into("<L", raw, at + offset, 10)  # claim 10 bytes unpacked
    with pytest.raises(SubmissionError) as info:
        inspect_upload(bytes(raw), filename="s.zip")  # every member is inflated once
    assert info.value.rule == "corrupt_zip"
    with pytest.raises(SubmissionError) as info:
        unpack(bytes(raw), tmp_path / "out", filename="s.zip")
    assert info.value.rule in {"corrupt_zip", "unpacked_too_large"}


def test_bzip2_and_lzma_members_are_bounded_by_their_own_budget() -> None:
    data = zip_bytes(
        {"controller.py": CONTROLLER, "model.bin": os.urandom(300_000)},
        compression=zipfile.ZIP_BZIP2,
    )
    assert inspect_upload(data, filename="s.zip").layout == "bare"
    assert rule_of(data, limits=UploadLimits(max_slow_bytes=200_000)) == "slow_compression"


def test_folders_count_like_files() -> None:
    """An inode each where the submission is unpacked: 1,200 folders is 1,201 entries."""
    folders = {f"data/d{i:04d}/x.txt": b"" for i in range(20)}
    info = inspect_upload(zip_bytes({"controller.py": CONTROLLER, **folders}), filename="s.zip")
    assert (info.files, info.folders) == (21, 21)
    limits = UploadLimits(max_files=40)
    assert rule_of(zip_bytes({"controller.py": CONTROLLER, **folders}), limits=limits) == (
        "too_many_files"
    )


def test_directory_with_a_symlink_or_fifo_is_rejected(tmp_path: Path) -> None:
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "controller.py").write_bytes(CONTROLLER)
    (sub / "data").symlink_to("/etc/passwd")
    with pytest.raises(SubmissionError) as info:
        inspect_path(sub)
    assert info.value.rule == "symlink"
    (sub / "data").unlink()
    os.mkfifo(sub / "pipe")
    with pytest.raises(SubmissionError) as info:
        unpack_path(sub, tmp_path / "out")
    assert info.value.rule == "special_file"

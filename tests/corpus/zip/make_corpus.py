"""Write the zip corpus: hostile and real-world zips, and cases.json with what each must get.

Run from the repository root: ``.venv/bin/python tests/corpus/zip/make_corpus.py``. Every zip is
uploaded both as a ROBO submission and as a CHEM submission (``tests/sandbox/test_zip_corpus.py``):
the zip safety is one implementation (``sandbox/archive.py``), so a hazard gets the same rule on
both tracks; a case says the rule for each (``ok``: accepted, and for CHEM scored like the CSV
named in ``scores_like``). Zips that must be big (a 1.4 M-entry directory) are built by
:func:`build` at test time instead of being stored. Entries carry a fixed date, so the files are
the same on every run; the expectations are written from the definitions below, never from
running the checks.
"""

from __future__ import annotations

import io
import json
import stat
import struct
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
BUNDLE = HERE.parents[2] / "bundles" / "lbd2021"
AJOO_PATH = "chem/prize_winners/1_Ajoo/submission.csv"
AJOO = (BUNDLE / AJOO_PATH).read_bytes()
DATE = (2021, 10, 1, 12, 0, 0)
CONTROLLER = (
    b"import numpy as np\n\n\nclass controller:\n    def __init__(self, system, d_control):\n"
    b"        self.p = d_control\n\n    def get_input(self, state, position, target):\n"
    b"        return np.zeros(self.p)\n"
)
CSV = b"ID,U1,U2,U3,U4,U5,U6,U7,U8\n"  # a placeholder: hazards are refused before it is read


def zero_csv() -> bytes:
    """Every instance of the template with all U = 0."""
    lines = (BUNDLE / "chem" / "starter_kit" / "submission_template.csv").read_text().splitlines()
    header = lines[0].split(",")
    u_cols = [i for i, name in enumerate(header) if name.startswith("U")]
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        for i in u_cols:
            cells[i] = "0.0"
        out.append(",".join(cells))
    return ("\n".join(out) + "\n").encode()


def info(name: str, *, mode: int | None = None, method: int = zipfile.ZIP_DEFLATED) -> zipfile.ZipInfo:
    entry = zipfile.ZipInfo(name, date_time=DATE)
    entry.compress_type = method
    entry.create_system = 3
    entry.external_attr = (mode if mode is not None else (stat.S_IFREG | 0o644)) << 16
    if name.endswith("/"):
        entry.external_attr = (stat.S_IFDIR | 0o755) << 16 | 0x10
    return entry


def make(entries: list[tuple[zipfile.ZipInfo | str, bytes]]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for entry, data in entries:
            zf.writestr(entry if isinstance(entry, zipfile.ZipInfo) else info(entry), data)
    return buffer.getvalue()


def base(*extra: tuple[zipfile.ZipInfo | str, bytes]) -> bytes:
    return make([("controller.py", CONTROLLER), ("submission.csv", CSV), *extra])


def corrupt_member(method: int, name: str = "submission.csv", data: bytes = AJOO[:20000]) -> bytes:
    """A zip whose member ``name`` has damaged compressed data (its header and sizes intact)."""
    others = [] if name == "controller.py" else [("controller.py", CONTROLLER)]
    raw = bytearray(make([*others, (info(name, method=method), data)]))
    start = raw.rfind(b"PK\x03\x04")
    name_len, extra_len = struct.unpack_from("<2H", raw, start + 26)
    body = start + 30 + name_len + extra_len
    size = struct.unpack_from("<L", raw, start + 18)[0]
    offset = 4 + 5 if method == zipfile.ZIP_LZMA else 0  # keep the LZMA properties header
    for i in range(body + offset + 16, body + size - 16, 7):
        raw[i] ^= 0x5A
    return bytes(raw)


def flag_encrypted(data: bytes) -> bytes:
    raw = bytearray(data)
    for signature, offset in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        at = raw.rfind(signature)  # zipfile cannot write it: set the "encrypted" flag by hand
        struct.pack_into("<H", raw, at + offset, 0x1)
    return bytes(raw)


def method_99(data: bytes) -> bytes:
    raw = bytearray(data)
    for signature, offset in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):
        at = raw.rfind(signature)
        struct.pack_into("<H", raw, at + offset, 99)  # the AES marker method
    return bytes(raw)


def overlapping() -> bytes:
    raw = bytearray(make([("controller.py", CONTROLLER), ("submission.csv", CSV)]))
    second = raw.rfind(b"PK\x01\x02")  # the central-directory record of submission.csv
    struct.pack_into("<L", raw, second + 42, 0)  # point it at controller.py's data
    return bytes(raw)


def wrong_crc() -> bytes:
    raw = bytearray(make([("controller.py", CONTROLLER), (info("submission.csv", method=zipfile.ZIP_STORED), AJOO[:5000])]))
    for signature, offset in ((b"PK\x03\x04", 14), (b"PK\x01\x02", 16)):
        at = raw.rfind(signature)
        struct.pack_into("<L", raw, at + offset, 0xDEADBEEF)
    return bytes(raw)


def lying_size() -> bytes:
    raw = bytearray(make([("controller.py", CONTROLLER), ("submission.csv", AJOO[:5000])]))
    for signature, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        at = raw.rfind(signature)  # the submission.csv records
        struct.pack_into("<L", raw, at + offset, 10)  # claim 10 bytes unpacked
    return bytes(raw)


def directory_lies() -> bytes:
    """2,500 entries whose end record claims 3: zipfile would parse them all."""
    raw = bytearray(make([("controller.py", CONTROLLER), *[(f"f{i:04d}", b"") for i in range(2500)]]))
    end = raw.rfind(b"PK\x05\x06")
    struct.pack_into("<2H", raw, end + 8, 3, 3)
    return bytes(raw)


def huge_directory(entries: int = 1_400_000) -> bytes:
    """A 63 MiB zip whose central directory lists ``entries`` empty files (built at test time).

    One real local entry; every directory record points at it (the entry-count check must refuse
    the archive before anything else looks at the records)."""
    name = b"x"
    local = struct.pack("<4s2B4HL2L2H", b"PK\x03\x04", 20, 0, 0, 0, 0, 0x21, 0, 0, 0, len(name), 0) + name
    record = struct.pack(
        "<4s4B4HL2L5H2L", b"PK\x01\x02", 20, 3, 20, 0, 0, 0, 0, 0x21, 0, 0, 0, len(name), 0, 0, 0, 0, 0, 0
    ) + name
    directory = record * entries
    end = struct.pack(
        "<4s4H2LH", b"PK\x05\x06", 0, 0, 0xFFFF, 0xFFFF, len(directory), len(local), 0
    )
    locator_at = len(local) + len(directory)
    zip64 = struct.pack(
        "<4sQ2H2L4Q", b"PK\x06\x06", 44, 45, 45, 0, 0, entries, entries, len(directory), len(local)
    )
    locator = struct.pack("<4sLQL", b"PK\x06\x07", 0, locator_at, 1)
    return local + directory + zip64 + locator + end


def notebook_2021(csv: bytes) -> bytes:
    """As the 2021 starter kit's notebook made it: ``ZipFile('submission.zip', mode='w')
    .write('submission.csv')`` -- stored, the file's mode, at the root."""
    return make([(info("submission.csv", method=zipfile.ZIP_STORED), csv)])


def many_folders() -> bytes:
    return make([*[(info(f"data/d{i:04d}/"), b"") for i in range(1200)], ("controller.py", CONTROLLER), ("submission.csv", zero_csv())])


def too_many_entries() -> bytes:
    return base(*[(f"f{i:04d}.txt", b"") for i in range(2001)])


def too_many_folders() -> bytes:
    return base(*[(info(f"d{i:04d}/"), b"") for i in range(2100)])


def implied_folders() -> bytes:
    return base(*[(f"d{i:04d}/f", b"") for i in range(1100)])


#: zips of thousands of entries (or 63 MiB) are built by the test from these recipes
BUILDERS: dict[str, Callable[[], bytes]] = {
    "huge_directory": huge_directory,
    "many_folders": many_folders,
    "too_many_entries": too_many_entries,
    "too_many_folders": too_many_folders,
    "implied_folders": implied_folders,
    "directory_lies": directory_lies,
}

cases: list[dict[str, Any]] = []
files: dict[str, bytes] = {}


def case(name: str, data: bytes | None, note: str, robo: str, chem: str, **extra: Any) -> None:
    entry: dict[str, Any] = {"name": name, "note": note, "robo": robo, "chem": chem, **extra}
    if data is not None:
        entry["file"] = f"{name}.zip"
        files[entry["file"]] = data
    else:
        entry["build"] = name
    cases.append(entry)


def main() -> None:
    case("notebook_2021", notebook_2021(AJOO), "the 2021 starter kit's submission.zip (Ajoo's CSV)", "no_entry_point", "ok", scores_like=f"bundle:{AJOO_PATH}")
    case(
        "nested_with_clutter",
        make([
            ("results/final/ajoo.CSV", AJOO),
            ("__MACOSX/results/final/._ajoo.CSV", b"\0\5\26\7"),
            ("results/.DS_Store", b"\0\0\0\1Bud1"),
            ("results/README.txt", b"our submission\n"),
        ]),
        "one CSV two folders deep, macOS clutter and a readme (ignored, with a warning)",
        "no_entry_point", "ok", scores_like=f"bundle:{AJOO_PATH}", chem_warning="README.txt",
    )  # fmt: skip
    case("two_csvs", make([("a.csv", CSV), ("b/c.csv", CSV)]), "two CSV files", "no_entry_point", "chem.zip_several_csv")
    case("no_csv", make([("notes.txt", b"hello\n"), ("model.pkl", b"\x80\x04")]), "no CSV at all", "no_entry_point", "chem.zip_no_csv")
    case("empty", make([]), "an empty zip", "no_entry_point", "chem.zip_no_csv")
    case(
        "many_folders", None,
        "1,200 empty folders: more inodes than the working directory's margin (scored, not a platform error)",
        "ok", "ok",
    )  # fmt: skip
    case("traversal", base(("../evil.py", b"x")), "an entry leaving the archive with ..", "path_traversal", "path_traversal")
    case("traversal_backslash", base(("..\\..\\evil.py", b"x")), "the same with Windows separators", "path_traversal", "path_traversal")
    case("absolute", base(("/etc/cron.d/evil", b"x")), "an absolute path", "absolute_path", "absolute_path")
    case("drive_letter", base(("C:\\Windows\\evil.dll", b"x")), "a Windows absolute path", "absolute_path", "absolute_path")
    case("control_character", base(("bad\x01name.py", b"x")), "a control character in a name", "bad_file_name", "bad_file_name")
    case("long_name_bytes", base(("日" * 90 + ".txt", b"x")), "a name of 94 characters but 274 bytes in UTF-8 (over the file-system's 255)", "bad_file_name", "bad_file_name")
    case("too_deep", base(("a/" * 30 + "deep.py", b"x")), "30 folders deep", "bad_file_name", "bad_file_name")
    case("symlink", base((info("link", mode=stat.S_IFLNK | 0o777), b"/etc/passwd")), "a symbolic link", "symlink", "symlink")
    case("char_device", base((info("tty", mode=stat.S_IFCHR | 0o666), b"")), "a character device", "special_file", "special_file")
    case("fifo", base((info("pipe", mode=stat.S_IFIFO | 0o666), b"")), "a named pipe", "special_file", "special_file")
    case("encrypted", flag_encrypted(base(("secret.py", b"x = 1\n"))), "an encrypted entry", "encrypted", "encrypted")
    case("unsupported_method", method_99(base(("aes.bin", b"xyz"))), "compression method 99 (AES)", "unsupported_compression", "unsupported_compression")
    case("case_duplicate", base(("SUBMISSION.CSV", CSV)), "two names that differ only in case", "duplicate_name", "duplicate_name")
    case("file_and_folder", base(("m", b""), ("m/x", b"")), "a name that is both a file and a folder", "duplicate_name", "duplicate_name")
    case("bomb", base(("zeros.bin", b"\0" * (64 << 20))), "64 MiB of zeros in 64 KiB", "zip_bomb", "zip_bomb")
    case("overlapping", overlapping(), "two entries sharing their bytes", "zip_bomb", "zip_bomb")
    case("too_many_entries", None, "2,003 entries", "too_many_files", "too_many_files")
    case("too_many_folders", None, "2,100 empty folders", "too_many_files", "too_many_files")
    case("implied_folders", None, "1,100 files, each in a folder of its own (2,200 inodes)", "too_many_files", "too_many_files")
    case("directory_lies", None, "2,501 entries; the end record claims 3", "too_many_files", "too_many_files")
    case("huge_directory", None, "a 63 MiB central directory listing 1.4 M entries (built by the test)", "too_many_files", "too_many_files")
    case("corrupt_lzma", corrupt_member(zipfile.ZIP_LZMA), "the CSV compressed with LZMA, its data damaged", "corrupt_zip", "corrupt_zip")
    case("corrupt_bzip2", corrupt_member(zipfile.ZIP_BZIP2), "the CSV compressed with bzip2, its data damaged", "corrupt_zip", "corrupt_zip")
    case("corrupt_deflate", corrupt_member(zipfile.ZIP_DEFLATED), "the CSV deflated, its data damaged", "corrupt_zip", "corrupt_zip")
    case(
        "corrupt_lzma_controller",
        corrupt_member(zipfile.ZIP_LZMA, "controller.py", CONTROLLER * 20)[:],
        "controller.py (the entry point, read at upload) compressed with LZMA, damaged",
        "corrupt_zip", "chem.zip_no_csv",
    )  # fmt: skip
    case("wrong_crc", wrong_crc(), "a stored CSV whose CRC does not match", "corrupt_zip", "corrupt_zip")
    case("lying_size", lying_size(), "a CSV whose directory claims 10 unpacked bytes", "corrupt_zip", "corrupt_zip")
    case("not_a_zip", b"PK\x03\x04garbage, not a zip", "zip magic, then garbage", "not_a_zip", "not_a_zip")
    whole = make([("controller.py", CONTROLLER), ("submission.csv", AJOO)])
    case("truncated", whole[: len(whole) // 2], "a zip cut off in the middle", "not_a_zip", "not_a_zip")
    for old in HERE.glob("*.zip"):
        old.unlink()
    for name, data in files.items():
        (HERE / name).write_bytes(data)
    (HERE / "cases.json").write_text(json.dumps({"cases": cases}, indent=1) + "\n")


if __name__ == "__main__":
    main()

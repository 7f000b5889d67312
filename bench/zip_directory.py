"""Benchmark: refusing a zip whose central directory lists 1.4 M entries, at upload.

Workload: the 63 MiB archive of ``tests/corpus/zip/make_corpus.py`` (``huge_directory``: one real
entry, 1.4 M directory records pointing at it, a zip64 end record). Measured in this process:

* ``refuse``: :func:`sandbox.submission.inspect_upload` on it, as the API runs it, until the
  ``too_many_files`` refusal (the end record's count is read first; the directory is not parsed);
* ``baseline``: what the check did before it read the end record first, ``zipfile.ZipFile`` on the
  bytes and ``infolist()`` (every record parsed into a ZipInfo), then the count compared;
* ``normal``: ``inspect_upload`` of a real-sized submission (a 2021-layout zip of 5 files), for
  scale.

Each is timed as process CPU time, best of ``--repeat`` rounds (baseline: one round, it is slow),
with the peak RSS growth of the baseline. Run: ``.venv/bin/python bench/zip_directory.py``. Ends
with ``name: value`` lines.
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import os
import resource
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

from sandbox.images import ImagePolicy
from sandbox.submission import inspect_upload
from simulators.bundle import default_bundle_path, load_bundle
from simulators.errors import SubmissionError

REPO = Path(__file__).resolve().parents[1]


def _recipes() -> Any:
    path = REPO / "tests" / "corpus" / "zip" / "make_corpus.py"
    spec = importlib.util.spec_from_file_location("zip_recipes", path)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cpu(fn: Any, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best


def _refuse(data: bytes) -> None:
    try:
        inspect_upload(data, filename="huge.zip")
    except SubmissionError as exc:
        if exc.rule != "too_many_files":
            raise RuntimeError(f"refused for another reason: {exc}") from exc
        return
    raise RuntimeError("the huge directory was accepted")


def _baseline(data: bytes) -> None:
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        assert len(archive.infolist()) > 2000


def _normal() -> bytes:
    corpus = REPO / "tests" / "corpus" / "robo" / "lbd2021_competition_image"
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(corpus.iterdir()):
            archive.write(path, f"team/{path.name}")
        archive.writestr("team/model.bin", os.urandom(1 << 20))
    return buffer.getvalue()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    data = _recipes().huge_directory()
    normal = _normal()
    refuse = _cpu(lambda: _refuse(data), args.repeat)
    policy = ImagePolicy.combine(load_bundle(default_bundle_path()).image_policy)
    ok = _cpu(lambda: inspect_upload(normal, filename="team.zip", policy=policy), args.repeat)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    baseline = _cpu(lambda: _baseline(data), 1)
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    print(f"archive: {len(data) / 2**20:.1f} MiB, 1400000 directory entries")
    print(f"load average: {os.getloadavg()[0]:.2f}")
    print(f"refuse_cpu_ms: {refuse * 1e3:.2f}")
    print(f"baseline_parse_cpu_ms: {baseline * 1e3:.0f}")
    print(f"baseline_peak_rss_growth_mib: {grown / 1024:.0f}")
    print(f"normal_inspect_cpu_ms: {ok * 1e3:.2f}")
    print(f"speedup_vs_parsing: {baseline / max(refuse, 1e-9):.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

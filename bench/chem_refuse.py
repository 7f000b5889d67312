"""Benchmark: CPU time the API spends refusing hostile CHEM uploads, against accepting a real file.

Every upload is validated synchronously in the API (``server.evaluation.validate.check_chem``:
the precheck, then the full parser), so a file that is expensive to refuse costs every other
participant. Each case below fills the CHEM phase's upload cap (16 MiB) with one shape; the
baseline, in the same run, is Ajoo's prize-winning file (201 KB, accepted). Figures are the
least CPU time (``time.process_time``) of ``--repeat`` runs, in ms, with the ratio to the
baseline:

* ``columns_1e6``: a header of a million columns (ID, U1..U8, then U1 again and again) and rows
  as wide -- the audit's file (3-13 s of API CPU before the width cap);
* ``blank_wide_lines``: line after line of 999 commas (1,000 empty fields, just under the width
  cap; blank lines are skipped, so only the csv module's split is spent on them);
* ``repeated_columns_1000``: 1,000 columns, U1 repeated 991 times, rows with an unknown ID
  (every copy is compared with the first);
* ``narrow_rows``: 9-column rows with an unknown ID up to the line cap (100,000 lines).

Run: ``.venv/bin/python bench/chem_refuse.py [--repeat N]``. Ends with ``name: value`` lines.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import simulators  # noqa: F401  (the BLAS pin, before numpy)
from server.evaluation.validate import check_chem
from server.services.competition_setup import UPLOAD_LIMITS
from simulators.bundle import default_bundle_path, load_bundle
from simulators.errors import SubmissionError

CAP = UPLOAD_LIMITS["chem"]
AJOO = default_bundle_path() / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv"
HEADER = b"ID," + b",".join(b"U%d" % j for j in range(1, 9))


def _fill(header: bytes, row: Callable[[int], bytes]) -> bytes:
    """``header`` and rows up to the cap (whole rows only)."""
    out, size, k = [header], len(header), 0
    while size + len(next_row := row(k)) <= CAP:
        out.append(next_row)
        size += len(next_row)
        k += 1
    return b"".join(out)


def cases() -> dict[str, bytes]:
    n = 10**6
    return {
        "columns_1e6": _fill(HEADER + b",U1" * n + b"\n", lambda k: b"x" + b",0" * (n + 8) + b"\n"),
        "blank_wide_lines": _fill(HEADER + b"\n", lambda k: b"," * 999 + b"\n"),
        "repeated_columns_1000": _fill(
            HEADER + b",U1" * 991 + b"\n", lambda k: b"x" + b",0" * 999 + b"\n"
        ),
        "narrow_rows": _fill(HEADER + b"\n", lambda k: b"x" + b",0" * 8 + b"\n"),
    }


def cpu_ms(data: bytes, repeat: int) -> tuple[float, str]:
    """Least CPU time of ``repeat`` validations, and the verdict (the rule, or ``accepted``)."""
    bundle = load_bundle(default_bundle_path())
    best, verdict = float("inf"), ""
    for _ in range(repeat):
        t0 = time.process_time()
        try:
            check_chem(bundle, data, filename="submission.csv", max_bytes=CAP)
            verdict = "accepted"
        except SubmissionError as exc:
            verdict = exc.rule
        best = min(best, time.process_time() - t0)
    return best * 1000, verdict


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    base_ms, base_verdict = cpu_ms(AJOO.read_bytes(), args.repeat)
    assert base_verdict == "accepted", base_verdict
    print(f"baseline_real_file_ms: {base_ms:.2f}")
    for name, data in cases().items():
        ms, verdict = cpu_ms(data, args.repeat)
        print(f"{name}_bytes: {len(data)}")
        print(f"{name}_verdict: {verdict}")
        print(f"{name}_ms: {ms:.2f}")
        print(f"{name}_ratio: {ms / base_ms:.1f}")
    print(f"load_average_1min: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""What a submission's provenance says, in words: the recorded JSON of an evaluation (what ran, on
what, with which limits, how long) turned into a few readable groups, and everything else listed
once, without empty values, duplicates or the per-trajectory timing blob (the timing plot shows
that).

Times are given as dates, durations as durations, sizes in KiB, and a controller's exit status is
explained when we ended the run ourselves (a scored ROBO evaluation stops its containers with
SIGKILL after the last trajectory: "exit 137, signal 9" is then normal).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from typing import Any

from leaderboard.formatting import duration, timestamp
from leaderboard.submission_page import Fact, FactGroup

#: recorded keys shown in a group (or deliberately left out): not repeated under "All values"
_SHOWN = {
    "submission_sha256",
    "submission.sha256",
    "submission.filename",
    "submission.layout",
    "submission.entry",
    "submission.entry_args",
    "submission.root",
    "submission.files",
    "submission.unpacked_bytes",
    "submission.image_name",
    "submission.profile",
    "submission.warnings",
    "image_profile",
    "evaluator_version",
    "evaluator",
    "bundle",
    "bundle_checksum",
    "worker_id",
    "worker_host",
    "worker_pid",
    "attempt",
    "timings.claimed_at",
    "timings.finished_at",
    "timings.seconds",
    "started_at",
    "finished_at",
    "wall_seconds",
    "runner",
    "runner.runner",
    "runner.isolated",
    "runner.image",
    "runner.image_digest",
    "runner.engine",
    "runner_warnings",
    "jobs",
    "n_trajectories",
    "late_steps",
    "failure_late_steps",
    "trajectory_timings",
    "controller_exit",
    "controller_startup_seconds",
    "method",
    "phase",
}
#: prefixes shown in a group of their own
_GROUPED = ("budgets.", "limits.", "numerics.")

SIGNALS = {9: "SIGKILL", 15: "SIGTERM", 6: "SIGABRT", 11: "SIGSEGV", 2: "SIGINT"}


def _flat(prefix: str, value: Any) -> Iterable[tuple[str, Any]]:
    if isinstance(value, Mapping):
        for key in sorted(value):
            yield from _flat(f"{prefix}.{key}" if prefix else str(key), value[key])
    else:
        yield prefix, value


def _empty(value: Any) -> bool:
    return value is None or value == "" or value == [] or value == {}


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list | tuple):
        if all(isinstance(v, str | int | float) for v in value):
            return ", ".join(_text(v) for v in value)
        text = json.dumps(value, default=str)
        return text if len(text) <= 300 else f"{text[:300]}… ({len(value)} entries)"
    return str(value)


def moment(value: Any) -> datetime | None:
    """A recorded time (ISO text or a Unix timestamp) as a datetime, if it is one."""
    if isinstance(value, int | float) and not isinstance(value, bool) and value > 1e9:
        return datetime.fromtimestamp(float(value), tz=UTC)
    if isinstance(value, str):
        try:
            return datetime.fromisoformat(value)
        except ValueError:
            return None
    return None


def _when(value: Any) -> str:
    found = moment(value)
    return timestamp(found) if found is not None else _text(value)


def _seconds(value: Any) -> str:
    if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        if value < 10:
            return f"{value:.2f} s"
        return duration(float(value))
    return _text(value)


def _kib(value: Any) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value / 1024:.1f} KiB ({value:,} bytes)"
    return _text(value)


def _bytes(value: Any) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
            if value >= size:
                return f"{value / size:g} {unit}"
        return f"{value} bytes"
    return _text(value)


def exit_fact(exits: Any, verdict: str | None) -> Fact | None:
    """How the controller's processes ended, explained."""
    if not isinstance(exits, list) or not exits:
        return None
    parts, notes = [], set()
    for entry in exits:
        if not isinstance(entry, Mapping):
            continue
        code, signal, oom = entry.get("exit_code"), entry.get("signal"), entry.get("oom_killed")
        text = f"exit {code}" if code is not None else "still running"
        if signal is not None:
            text += f", signal {signal} ({SIGNALS.get(int(signal), 'signal')})"
        parts.append(text)
        if oom:
            notes.add("killed by the kernel for going over the memory limit")
        elif code == 0 and signal is None:
            notes.add("the controller exited by itself, without an error")
        elif verdict == "scored" and (signal in (9, 15) or code in (137, 143, -9, -15)):
            notes.add(
                "we stopped the controller after its last trajectory: that is how every scored "
                "run ends, not an error"
            )
        elif verdict in ("timeout", "protocol_error", "memory_limit", "invalid_submission"):
            notes.add("we stopped the controller when the evaluation ended (see the verdict)")
    if not parts:
        return None
    label = "Controller exit" if len(parts) == 1 else f"Controller exits ({len(parts)} jobs)"
    return Fact(label, "; ".join(dict.fromkeys(parts)), "; ".join(sorted(notes)))


def _timing_fact(timings: Any, late: Any) -> Fact | None:
    if not isinstance(timings, list) or not timings:
        return None
    answer = [t.get("answer_seconds") for t in timings if isinstance(t, Mapping)]
    p50 = [t.get("answer_ms_p50") for t in timings if isinstance(t, Mapping)]
    worst = [t.get("answer_ms_max") for t in timings if isinstance(t, Mapping)]
    answer_s = math.fsum(a for a in answer if isinstance(a, int | float))
    p50s = sorted(v for v in p50 if isinstance(v, int | float))
    worsts = [v for v in worst if isinstance(v, int | float)]
    value = f"{len(timings)} trajectories, {_seconds(answer_s)} waiting for answers"
    if p50s:
        value += f"; typical answer {p50s[len(p50s) // 2]:.2f} ms"
    if worsts:
        value += f", slowest {max(worsts):.1f} ms"
    if isinstance(late, int):
        value += f"; {late} late step{'s' if late != 1 else ''}"
    return Fact("Controller time", value, "per step: the timing plot above")


def groups(
    recorded: Mapping[str, Any],
    *,
    submission_size: int,
    evaluation_id: int | None,
    result_set_id: int | None,
    attempts: int | None,
    verdict: str | None,
    db_sha256: str,
) -> tuple[tuple[FactGroup, ...], tuple[Fact, ...]]:
    """(the readable groups, every other recorded value) of one evaluation's provenance."""
    flat = dict(_flat("", dict(recorded)))

    def fact(label: str, key: str, show: Any = _text, note: str = "") -> Fact | None:
        value = flat.get(key)
        return None if _empty(value) else Fact(label, show(value), note)

    def keep(*facts: Fact | None) -> tuple[Fact, ...]:
        return tuple(f for f in facts if f is not None)

    sha = flat.get("submission_sha256") or flat.get("submission.sha256") or db_sha256
    entry = flat.get("submission.entry")
    if entry and flat.get("submission.root"):
        entry = f"{flat['submission.root']}{entry}"
    submission = keep(
        Fact("sha256", str(sha)),
        Fact("Size", _kib(submission_size)),
        fact("Layout", "submission.layout"),
        Fact("Entry point", str(entry)) if entry else None,
        fact("Files", "submission.files"),
        fact("Unpacked", "submission.unpacked_bytes", _kib),
        fact("Image named in metadata", "submission.image_name"),
        fact("Runtime", "image_profile") or fact("Runtime", "submission.profile"),
    )
    attempt = flat.get("attempt")
    evaluation = keep(
        Fact("Evaluation", str(evaluation_id)) if evaluation_id is not None else None,
        Fact("Result set", str(result_set_id)) if result_set_id is not None else None,
        Fact("Attempt", f"{attempt} of {attempts}" if attempt and attempts else str(attempts))
        if attempts
        else None,
        fact("Evaluator", "evaluator_version") or fact("Evaluator", "evaluator"),
        fact("Method", "method"),
        Fact(
            "Bundle",
            f"{flat.get('bundle') or 'competition data'}, checksum "
            f"{str(flat.get('bundle_checksum'))[:16]}…",
        )
        if flat.get("bundle_checksum")
        else None,
        fact("Worker", "worker_id"),
        fact("Started", "timings.claimed_at", _when),
        fact("Finished", "timings.finished_at", _when),
        fact("Took", "timings.seconds", _seconds),
    )
    runner = flat.get("runner")
    run = keep(
        Fact("Runner", str(runner)) if isinstance(runner, str) else fact("Runner", "runner.runner"),
        fact("Isolated", "runner.isolated"),
        fact("Image", "runner.image"),
        fact("Image digest", "runner.image_digest"),
        fact("Engine", "runner.engine"),
        fact("Parallel jobs", "jobs"),
        fact("Trajectories", "n_trajectories"),
        _timing_fact(flat.get("trajectory_timings"), flat.get("late_steps")),
        fact("Start-up", "controller_startup_seconds", lambda v: ", ".join(map(_seconds, v))),
        exit_fact(flat.get("controller_exit"), verdict),
        fact("Run took", "wall_seconds", _seconds),
        fact("Runner warnings", "runner_warnings"),
    )
    budgets = keep(
        *(
            Fact(key.removeprefix("budgets."), _seconds(v) if key.endswith("_s") else _text(v))
            for key, v in flat.items()
            if key.startswith("budgets.") and not _empty(v)
        )
    )
    limits = keep(
        *(
            Fact(
                key.removeprefix("limits."),
                _bytes(v) if key.endswith("bytes") else _text(v),
            )
            for key, v in flat.items()
            if key.startswith("limits.") and not _empty(v)
        )
    )
    numerics = keep(
        *(
            Fact(key.removeprefix("numerics."), _text(v))
            for key, v in flat.items()
            if key.startswith("numerics.") and not _empty(v)
        )
    )
    out = [
        FactGroup("Submission", submission),
        FactGroup("Evaluation", evaluation),
        FactGroup("Controller run", run),
        FactGroup("Budgets", budgets),
        FactGroup("Limits", limits),
        FactGroup("Numerics", numerics),
    ]
    rest = tuple(
        Fact(key, _when(v) if key.endswith("_at") else _text(v))
        for key, v in flat.items()
        if key not in _SHOWN
        and not key.startswith(_GROUPED)
        and not key.startswith(("runner.", "submission.", "timings."))
        and not _empty(v)
    )
    return tuple(g for g in out if g.facts), rest

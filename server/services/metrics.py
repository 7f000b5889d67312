"""``/metrics`` in the Prometheus text exposition format (version 0.0.4), computed from the
database, so every API process reports the same truth whichever worker did the work.

Without an organizer's token the evaluation figures leave out the phases whose scores are
hidden from participants (a final phase before publication): counting its evaluations by state
would show the public when teams submit and when results come in. Give the scraper an
organizer's token (``Authorization: Bearer``) to see every phase."""

from __future__ import annotations

import math
from collections import defaultdict
from datetime import datetime

from sqlalchemy.orm import Session

from server.services import queue_status
from server.services.visibility import hidden_phase_ids
from server.settings import Settings

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"
DURATION_BUCKETS = (0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600, 1800, 3600, 7200, math.inf)


def _label(value: str) -> str:
    return value.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _fmt(value: float) -> str:
    if math.isinf(value):
        return "+Inf" if value > 0 else "-Inf"
    return repr(float(value)) if not float(value).is_integer() else str(int(value))


class _Writer:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def family(self, name: str, kind: str, help_text: str) -> None:
        self.lines.append(f"# HELP {name} {help_text}")
        self.lines.append(f"# TYPE {name} {kind}")

    def sample(self, name: str, value: float, **labels: str) -> None:
        rendered = ",".join(f'{k}="{_label(v)}"' for k, v in labels.items())
        self.lines.append(
            f"{name}{{{rendered}}} {_fmt(value)}" if rendered else f"{name} {_fmt(value)}"
        )

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def render(session: Session, settings: Settings, now: datetime, *, organizer: bool) -> str:
    """The metrics text; ``organizer``: every phase, else only phases with visible scores."""
    w = _Writer()
    hidden = set() if organizer else hidden_phase_ids(session)
    states = queue_status.by_state(session, hidden)
    w.family("lbd_queue_depth", "gauge", "Evaluations waiting for a worker.")
    w.sample("lbd_queue_depth", states.get("queued", 0))

    w.family("lbd_evaluations", "gauge", "Evaluations by track and state.")
    for track, counts in sorted(queue_status.by_track_state(session, hidden).items()):
        for state, n in sorted(counts.items()):
            w.sample("lbd_evaluations", n, track=track, state=state)

    w.family("lbd_evaluations_finished", "gauge", "Finished evaluations by track and verdict.")
    for (track, verdict), n in sorted(queue_status.by_track_verdict(session, hidden).items()):
        w.sample("lbd_evaluations_finished", n, track=track, verdict=verdict)

    oldest = queue_status.oldest_queued(session, hidden)
    w.family("lbd_oldest_queued_age_seconds", "gauge", "Age of the oldest queued evaluation.")
    w.sample("lbd_oldest_queued_age_seconds", (now - oldest).total_seconds() if oldest else 0.0)

    w.family("lbd_evaluation_duration_seconds", "histogram", "Run time of finished evaluations.")
    per_track: dict[str, list[float]] = defaultdict(list)
    for track, seconds in queue_status.durations(session, hidden):
        per_track[track].append(seconds)
    for track, values in sorted(per_track.items()):
        for bound in DURATION_BUCKETS:
            w.sample(
                "lbd_evaluation_duration_seconds_bucket",
                sum(1 for v in values if v <= bound),
                track=track,
                le=_fmt(bound),
            )
        w.sample("lbd_evaluation_duration_seconds_sum", sum(values), track=track)
        w.sample("lbd_evaluation_duration_seconds_count", len(values), track=track)

    views = queue_status.workers(session, settings, now)
    w.family("lbd_worker_up", "gauge", "1 if the worker's heartbeat is recent.")
    for v in views:
        w.sample("lbd_worker_up", 1 if v.alive else 0, worker=v.record.id)
    w.family("lbd_worker_heartbeat_timestamp_seconds", "gauge", "Last heartbeat (Unix time).")
    for v in views:
        w.sample(
            "lbd_worker_heartbeat_timestamp_seconds",
            v.record.heartbeat_at.timestamp(),
            worker=v.record.id,
        )
    w.family("lbd_worker_heartbeat_age_seconds", "gauge", "Seconds since the last heartbeat.")
    for v in views:
        w.sample("lbd_worker_heartbeat_age_seconds", v.age_s, worker=v.record.id)
    w.family("lbd_workers_alive", "gauge", "Workers with a recent heartbeat.")
    w.sample("lbd_workers_alive", sum(1 for v in views if v.alive))
    return w.text()

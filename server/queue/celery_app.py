"""The Celery application of ``LBD_QUEUE=celery``: one task, one queue per track, Redis broker.

A message is only a wake-up carrying an evaluation id; the database is the source of truth
(docs/DESIGN.md, "The path of a submission"). So the configuration favours "never lose work,
tolerate duplicates":

* ``task_acks_late`` + ``worker_prefetch_multiplier=1``: a worker holds one unacknowledged
  message, the one it is evaluating, and acknowledges it only when the task returns. A worker
  that dies leaves it unacknowledged; Redis delivers it again after the visibility timeout, and
  long before that the janitor requeues the evaluation (its lease lapsed) and dispatches it anew.
  Whichever message arrives first claims the row; the other finds nothing to claim.
* No result backend: outcomes are recorded in the database by the worker, exactly once, under
  its lease.
* Queues ``lbd.chem`` and ``lbd.robo``: a worker consumes only the tracks it can evaluate, so a
  machine without Docker never receives ROBO work.
* ``worker_cancel_long_running_tasks_on_connection_loss=False``: a Redis outage must not stop
  evaluations in progress; their leases live in the database, not in the broker.
"""

from __future__ import annotations

from celery import Celery
from kombu.entity import Queue

from server.settings import Settings
from simulators.names import TRACKS

TASK = "lbd.evaluate"


def queue_name(track: str) -> str:
    return f"lbd.{track}"


def _queue(track: str) -> Queue:
    return Queue(queue_name(track), routing_key=queue_name(track))  # type: ignore[no-untyped-call]


def make_celery(settings: Settings, *, producer: bool = False) -> Celery:
    """A Celery app for ``settings`` (not the process's current app; nothing is imported).

    ``producer``: for publishing only (the dispatcher); a publish to an unreachable Redis then
    fails after one quick retry instead of retrying for seconds, and the dispatcher keeps the ids.
    """
    app = Celery("lbd", broker=settings.redis_url, set_as_current=False)
    app.conf.update(
        task_acks_late=True,
        task_acks_on_failure_or_timeout=True,
        task_reject_on_worker_lost=False,
        worker_prefetch_multiplier=1,
        task_ignore_result=True,
        result_backend=None,
        task_serializer="json",
        accept_content=["json"],
        task_queues=[_queue(t) for t in TRACKS],
        task_default_queue=queue_name("chem"),
        task_default_exchange_type="direct",
        task_routes={TASK: {"queue": queue_name("chem")}},
        broker_connection_retry_on_startup=True,
        broker_connection_max_retries=None,
        broker_connection_timeout=3.0,
        broker_heartbeat=0,
        broker_pool_limit=4,
        broker_transport_options={
            "visibility_timeout": settings.celery_visibility_timeout_seconds,
            "socket_connect_timeout": 3.0,
            "socket_timeout": 10.0,
            "socket_keepalive": True,
            "health_check_interval": 10,
            "retry_on_timeout": True,
            **({"max_retries": 1, "interval_start": 0, "interval_step": 0.2} if producer else {}),
        },
        worker_cancel_long_running_tasks_on_connection_loss=False,
        worker_enable_remote_control=False,
        worker_send_task_events=False,
        task_send_sent_event=False,
        worker_hijack_root_logger=False,
        worker_redirect_stdouts=False,
    )
    return app

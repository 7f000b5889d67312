"""The application of one HTTP worker process of ``lbd serve --api-processes N`` (N > 1).

uvicorn starts N such processes, each calling :func:`create_app_from_env` (``factory=True``): they
read the same ``LBD_*`` environment as the supervising ``lbd serve`` (which wrote its command-line
overrides into it), open their own database connections and leaderboard cache, and dispatch:

* ``LBD_QUEUE=celery``: to Redis, through a dispatcher of their own;
* embedded: to the supervisor's executor, through a wake-up datagram
  (:mod:`server.queue.wakeup`).

They never migrate, load the competition, evaluate or sweep: the supervisor did or does that,
once.
"""

from __future__ import annotations

import gc

from fastapi import FastAPI

from server import http_protocol
from server.app import create_app
from server.bootstrap import open_database
from server.queue.dispatch import Dispatcher
from server.queue.wakeup import WakeupDispatcher, socket_address
from server.settings import QueueMode, Settings


def create_app_from_env() -> FastAPI:
    settings = Settings()
    http_protocol.configure(settings)  # the connections uvicorn accepts in this process
    db = open_database(settings, upgrade=False)
    dispatcher: Dispatcher
    if settings.queue is QueueMode.CELERY:
        from server.queue.celery_dispatch import CeleryDispatcher

        dispatcher = CeleryDispatcher(settings, db).start()
    else:
        dispatcher = WakeupDispatcher(socket_address(settings.data_dir))
    app = create_app(settings, database=db, dispatcher=dispatcher)
    gc.freeze()  # start-up objects (bundle, models, routes) leave the collector's generations
    return app

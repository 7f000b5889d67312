"""How far this host's clock is from the database server's.

Lease expiries are written with the worker's clock and compared by the janitor with the clock of
the host that runs ``lbd serve``: with leases of a few seconds, hosts whose clocks disagree by a
good part of a lease would have healthy evaluations taken away (or dead ones kept too long). The
database server is the one clock every process reaches, so each worker measures its offset from
it when it starts and warns when the offset is a sizeable part of the lease.
"""

from __future__ import annotations

import logging
import time

from sqlalchemy import text

from server.db.engine import Database

log = logging.getLogger(__name__)

#: an offset above this fraction of ``lease_seconds`` is worth a warning
WARN_FRACTION = 0.25


def offset_seconds(db: Database) -> float | None:
    """The database server's clock minus this host's, in seconds (error at most half a round
    trip); None on SQLite, whose clock is this host's own."""
    if db.dialect != "postgresql":
        return None
    with db.engine.connect() as conn:
        before = time.time()
        server = conn.execute(text("SELECT extract(epoch FROM clock_timestamp())")).scalar_one()
        after = time.time()
    return float(server) - (before + after) / 2


def warn_if_skewed(db: Database, lease_seconds: float, who: str) -> float | None:
    """Measure the offset and log a warning when it is too large for leases of this length."""
    try:
        offset = offset_seconds(db)
    except Exception as exc:  # the first heartbeat will say more; never refuse to start for this
        log.warning("could not compare this host's clock with the database's: %s", exc)
        return None
    if offset is not None and abs(offset) > WARN_FRACTION * lease_seconds:
        log.warning(
            "%s: this host's clock is %.2f s %s the database server's; with leases of %g s the "
            "janitor may take healthy evaluations away or keep dead ones: synchronise the "
            "clocks (NTP)",
            who,
            abs(offset),
            "behind" if offset > 0 else "ahead of",
            lease_seconds,
        )
    return offset

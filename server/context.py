"""What a running service holds: settings, database, dispatcher, bundles, and the process's
leaderboard cache.

Built once by the entry point and handed to :func:`server.app.create_app`; request handlers get it
from ``request.app.state.ctx``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from server.boards.cache import BoardCache
from server.boards.generation_reads import GenerationReads
from server.db.engine import Database
from server.db.loop_connections import LoopConnections
from server.evaluation.bundles import cached_bundle, local_bundle_path
from server.queue.dispatch import Dispatcher, NullDispatcher
from server.settings import Settings
from simulators.bundle import Bundle

if TYPE_CHECKING:  # the services import this module
    from server.services.submissions import AsyncAccepts
    from server.services.upload_target import AsyncTargetReads


@dataclass
class ServiceContext:
    settings: Settings
    db: Database
    dispatcher: Dispatcher = field(default_factory=NullDispatcher)
    boards: BoardCache = field(default_factory=BoardCache)
    #: :meth:`bundle` by (recorded path, checksum)
    _bundles: dict[tuple[str, str], Bundle] = field(default_factory=dict, repr=False)

    @classmethod
    def build(
        cls, settings: Settings, *, db: Database | None = None, dispatcher: Dispatcher | None = None
    ) -> ServiceContext:
        return cls(
            settings=settings,
            db=db or Database(settings.resolved_database_url()),
            dispatcher=dispatcher or NullDispatcher(),
            boards=BoardCache(enabled=settings.leaderboard_cache),
        )

    @functools.cached_property
    def generations(self) -> GenerationReads:
        """The leaderboard route's generation reads (the event loop's own connection)."""
        return GenerationReads(self.db.engine, self.db.url)

    @functools.cached_property
    def loop_connections(self) -> LoopConnections | None:
        """The event loop's own connections for an upload's two statements (PostgreSQL; None:
        they run in the thread pool)."""
        if self.db.dialect != "postgresql":
            return None
        return LoopConnections(self.db.url, self.settings.api_threads)

    @functools.cached_property
    def upload_targets(self) -> AsyncTargetReads | None:
        """An upload's target read on :attr:`loop_connections` (None: in the thread pool)."""
        from server.services.upload_target import AsyncTargetReads

        connections = self.loop_connections
        if connections is None:
            return None
        return AsyncTargetReads(connections, self.db.engine.dialect)

    @functools.cached_property
    def upload_accepts(self) -> AsyncAccepts | None:
        """A CHEM upload's one-statement accept on :attr:`loop_connections` (None: in the pool)."""
        from server.services.submissions import AsyncAccepts

        connections = self.loop_connections
        if connections is None:
            return None
        return AsyncAccepts(connections, self.db.engine.dialect)

    def bundle(self, path: str, checksum: str | None = None) -> Bundle:
        """The competition's bundle: at its recorded path, or (same checksum) at ours.

        With a checksum the answer is kept for the process: the bundle is the one with that
        checksum wherever it was found, so it cannot go stale (and every upload asks)."""
        if checksum is None:
            return cached_bundle(path, checksum)
        found = self._bundles.get((path, checksum))
        if found is None:
            local = str(local_bundle_path(path, checksum, self.settings.resolved_bundle_path()))
            found = cached_bundle(local, checksum)
            self._bundles[(path, checksum)] = found
        return found

    @property
    def downloads_dir(self) -> Path:
        return self.settings.data_dir / "downloads"

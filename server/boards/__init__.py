"""The leaderboard machinery below the services: a phase's board generation and its invalidation
rule (:mod:`.generation`), its reads outside a session (:mod:`.generation_reads`), the caches
tagged with it (:mod:`.cache`), the board computation (:mod:`.computation`) and the figures of
finished evaluations it keeps per process (:mod:`.figures`).

Imports only the database layer, the pure ``leaderboard`` package and ``sandbox.verdicts`` (an
import-linter contract forbids services, web, api, queue and cli).
"""

from server.boards import invalidation as invalidation  # its session events: imported, installed

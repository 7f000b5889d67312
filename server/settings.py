"""The service's settings: environment variables with the prefix ``LBD_`` (pydantic-settings).

Read once by an entry point (``lbd serve``, ``lbd worker``, ``lbd admin``) and passed down; nothing
reads the environment at import time. Every field below is ``LBD_<NAME>`` in the environment, e.g.
``LBD_DATABASE_URL``, ``LBD_QUEUE``, ``LBD_WORKERS``, ``LBD_ALLOW_LOCAL_RUNNER``.

Queue modes. ``LBD_QUEUE=embedded`` (default): ``lbd serve`` runs ``LBD_WORKERS`` evaluation
processes itself. ``LBD_QUEUE=celery``: ``lbd serve`` dispatches to Redis (``LBD_REDIS_URL``) and
``lbd worker`` processes evaluate, each one at a time, on any machine that reaches the database,
Redis and (for ROBO) a Docker engine; the submission bytes come from the database, the bundle is
found by checksum. In both modes the database is the source of truth: leases
(``LBD_LEASE_SECONDS``, renewed every ``LBD_HEARTBEAT_SECONDS``), the janitor of ``lbd serve``
(every ``LBD_JANITOR_SECONDS``: requeues lapsed leases up to ``LBD_MAX_ATTEMPTS``, re-dispatches
rows not claimed within ``LBD_DISPATCH_TIMEOUT_SECONDS`` -- doubling up to 8x -- and every queued
row at once after a Redis restart), deadlines on every state.

Draining a Celery worker: SIGTERM (what ``docker stop`` sends) lets the current evaluation run up
to ``LBD_DRAIN_SECONDS`` more, then hands it back to the queue (the attempt is not counted) and
exits 0; SIGQUIT hands it back at once. Give ``docker stop`` a grace period above the drain time.

ROBO controllers: ``LBD_ROBO_MEMORY_BYTES``, ``_PIDS``, ``_CPUS``, ``_TMP_BYTES``, ``_SHM_BYTES``
default to the sandbox's limits; a value above the sandbox's server cap is lowered to it (the
entry points warn at start), a value that makes no sense is refused. ``LBD_RUNNER_ALLOWLIST``
(the organizer's image allowlist) is read once, at start; the upload check and the workers use
that same list. :func:`load_settings` reports every refused value on a line naming its variable.
"""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from pydantic import Field, PrivateAttr, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from sandbox.runners.names import RequestedRunner
from simulators import blas

if TYPE_CHECKING:
    from sandbox.cores import CorePlan
    from sandbox.images import ImageAllowlist
    from sandbox.runners.base import ResourceLimits

#: setting -> the field of :class:`sandbox.runners.base.ResourceLimits` it sets
ROBO_LIMIT_SETTINGS: Final = {
    "robo_memory_bytes": "memory_bytes",
    "robo_pids": "pids",
    "robo_cpus": "cpus",
    "robo_tmp_bytes": "tmp_bytes",
    "robo_shm_bytes": "shm_bytes",
}
#: a Docker engine refuses a container memory limit below 6 MiB
DOCKER_MIN_MEMORY_BYTES: Final = 6 << 20
#: the Docker runner's smallest CFS quota (1 ms per 10 ms period): less would not be honoured
MIN_CPUS: Final = 0.1
#: what an allowlist file may hold (the format of ``sandbox.images.ImageAllowlist.from_file``)
_ALLOWLIST_KEYS: Final = frozenset({"images", "default_profile", "unknown_images", "imported"})


class QueueMode(StrEnum):
    EMBEDDED = "embedded"
    CELERY = "celery"


class Settings(BaseSettings):
    """Everything configurable about a deployment; defaults give the single-machine setup."""

    model_config = SettingsConfigDict(env_prefix="LBD_", extra="ignore")

    #: the file of ``runner_allowlist`` and what it held when read
    _allowlist: tuple[Path, ImageAllowlist] | None = PrivateAttr(default=None)

    # storage
    data_dir: Path = Field(
        default=Path("var/lbd"),
        description="the SQLite file (default database), download caches, and a local cache of "
        "submission files (their bytes live in the database)",
    )
    database_url: str | None = Field(
        default=None, description="SQLAlchemy URL; default: a SQLite file in data_dir"
    )

    # HTTP
    host: str = Field(default="127.0.0.1", description="lbd serve: interface to listen on")
    port: int = Field(default=8000, description="lbd serve: TCP port")
    max_upload_bytes: int = Field(
        default=64 * 1024 * 1024, description="hard cap on any upload body"
    )
    max_concurrent_uploads: int = Field(
        default=4,
        ge=1,
        description="uploads one user may have in progress at once, per API process; one more "
        "is refused (429, too_many_concurrent_uploads) before its body is read",
    )
    http_header_timeout_seconds: float = Field(
        default=10.0,
        gt=0,
        description="lbd serve: a request's headers must arrive within this long of its first "
        "byte (or of the connection's opening); then 408 and the connection closes",
    )
    http_body_idle_seconds: float = Field(
        default=30.0,
        gt=0,
        description="lbd serve: a request body that sends nothing for this long (time the "
        "server itself paused reading excepted) ends its connection",
    )
    http_max_header_bytes: int = Field(
        default=64 * 1024, ge=1024, description="lbd serve: request headers larger than this: 431"
    )
    http_max_connections: int = Field(
        default=1000,
        ge=1,
        description="lbd serve: open connections per API process; requests beyond them get 503",
    )
    session_idle_seconds: float = Field(
        default=12 * 3600.0,
        gt=0,
        description="a signed-in browser not used for this long is signed out (the pages' "
        "session; API tokens do not expire)",
    )
    session_absolute_seconds: float = Field(
        default=7 * 24 * 3600.0,
        gt=0,
        description="a browser session ends this long after sign-in however much it is used; "
        "also the cookie's Max-Age. Both limits apply at once to sessions already open",
    )

    # competition
    bundle_path: Path | None = Field(
        default=None, description="competition bundle; default: lbd2021"
    )
    load_competition: bool = Field(
        default=True, description="load the bundle's competition at start"
    )
    create_organizer: bool = Field(default=True, description="create an organizer at first start")

    # queue and workers
    queue: QueueMode = Field(
        default=QueueMode.EMBEDDED,
        description="embedded: lbd serve evaluates in its own worker processes (one machine, no "
        "other service); celery: lbd serve dispatches to Celery over Redis and `lbd worker` "
        "processes evaluate, on any machine that reaches the database, Redis and a Docker engine",
    )
    redis_url: str = Field(
        default="redis://127.0.0.1:6379/0",
        description="Celery broker (queue=celery); only carries wake-ups: the database is the "
        "truth, a lost message delays an evaluation until the janitor re-dispatches it",
    )
    celery_visibility_timeout_seconds: float = Field(
        default=3600.0,
        gt=0,
        description="Redis transport: an unacknowledged message (its worker died) is delivered "
        "again after this long. Correctness does not depend on it: a redelivery while the "
        "evaluation runs is discarded by the conditional claim, and the janitor requeues a dead "
        "worker's evaluation after lease_seconds",
    )
    worker_tracks: str = Field(
        default="auto",
        description="lbd worker: comma-separated tracks to take (chem,robo); auto: chem, and robo "
        "when an isolated runner (or the allowed local runner) is available",
    )
    drain_seconds: float = Field(
        default=30.0,
        ge=0,
        description="lbd worker on SIGTERM (warm shutdown): the current evaluation may run this "
        "much longer; then it is stopped and handed back to the queue (uncounted attempt) and "
        "the worker exits. A second SIGTERM or SIGQUIT hands it back at once",
    )
    api_processes: int = Field(
        default=1,
        ge=1,
        description="lbd serve: HTTP worker processes (uvicorn); the embedded executor and the "
        "janitor always run once, in the supervising process",
    )
    api_threads: int = Field(
        default=8,
        ge=1,
        description="threads per API process for blocking work (database, validation); the "
        "work is mostly CPU under one interpreter lock, so more threads only add contention "
        "(measured: 8 beat 40 by 15-40% in uploads per second)",
    )
    leaderboard_cache: bool = Field(
        default=True,
        description="cache leaderboards per phase, keyed by a generation counter that every "
        "change to a board bumps in its own transaction (never stale)",
    )
    workers: int = Field(
        default=1, ge=0, description="embedded worker processes started by lbd serve"
    )
    robo_jobs: int = Field(default=1, ge=1, description="parallel ROBO episodes per worker")
    allow_local_runner: bool = Field(
        default=False,
        description="run ROBO controllers as plain subprocesses when no Docker engine answers "
        "(NO isolation: trusted code only)",
    )
    runner: RequestedRunner = Field(
        default="auto",
        description="auto: docker when an engine answers, else local only if allowed",
    )
    robo_runtime: str | None = Field(
        default=None,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$",
        description="the container runtime of ROBO controllers, as the Docker engine names it; "
        "runsc runs them under gVisor (a kernel of its own between the controller and the host; "
        "Debian's package runsc, registered in the engine's daemon.json `runtimes` with the "
        "runtimeArgs --network=none and --host-uds=create: docs/operations.md, gVisor). Unset: the "
        "engine's default (runc). "
        "A worker whose engine lacks the runtime does not take ROBO evaluations",
    )
    lease_seconds: float = Field(
        default=6.0,
        gt=0,
        description="a claim lapses unless renewed within this long: the janitor then gives a "
        "dead worker's evaluation to another (about lease_seconds + janitor_seconds after the "
        "kill), and a worker whose renewals did not reach the database in time stops its "
        "evaluation. At least twice heartbeat_seconds; hosts' clocks must agree to well within "
        "it (NTP)",
    )
    heartbeat_seconds: float = Field(
        default=1.5,
        gt=0,
        description="workers renew their lease and record progress this often (a renewal may "
        "be late by lease_seconds minus this before the claim lapses)",
    )
    max_attempts: int = Field(
        default=3, ge=1, description="claims of one evaluation before worker_lost"
    )
    dispatch_timeout_seconds: float = Field(
        default=120.0, gt=0, description="a queued row not claimed by then is dispatched again"
    )
    queue_timeout_seconds: float = Field(
        default=7 * 24 * 3600.0, gt=0, description="a row queued this long fails: no_worker"
    )
    chem_run_timeout_seconds: float = Field(
        default=900.0, gt=0, description="a CHEM evaluation still running after this is taken back"
    )
    robo_run_slack_seconds: float = Field(
        default=1800.0,
        gt=0,
        description="added to a ROBO phase's total budget for the run deadline",
    )
    janitor_seconds: float = Field(
        default=1.0,
        gt=0,
        description="interval of the janitor sweep (requeues lapsed leases, re-dispatches "
        "overdue rows)",
    )
    poll_seconds: float = Field(default=2.0, gt=0, description="idle workers look for queued rows")
    keep_curves: bool = Field(
        default=True,
        description="store what the plots draw: CHEM Y(t) and controls, ROBO paths, controls and "
        "answer times",
    )
    log_tail_bytes: int = Field(
        default=8192, ge=0, description="ROBO controller output kept with a result (the tail)"
    )

    # numerics
    openblas_coretype: str = Field(
        default=blas.DEFAULT_CORETYPE,
        description="the OpenBLAS kernel every score is computed with, in the worker, `lbd score` "
        "and every controller container, whatever OPENBLAS_CORETYPE the caller has; a kernel "
        "name as OpenBLAS reports it. The default, Haswell (AVX2 + FMA), runs on every x86-64 "
        "worker with AVX2 and FMA; give every worker the same value, or scores differ in the "
        "last bits. Read from the environment before numpy loads (simulators.blas), so set it "
        "there; a worker whose CPU cannot run it refuses to start",
    )
    openblas_l2_size: int = Field(
        default=int(blas.DEFAULT_L2_SIZE),
        gt=0,
        description="the L2 cache size (KiB) OpenBLAS is told, which sets its GEMM blocking (some "
        "virtual machines report none); read from the environment like openblas_coretype",
    )

    # ROBO controllers
    robo_memory_bytes: int = Field(
        default=1 << 30,
        ge=DOCKER_MIN_MEMORY_BYTES,
        description="RAM of one ROBO controller, swap included (it gets none); at least 6291456, "
        "the least a Docker engine accepts; server cap 4294967296 (a larger value is lowered "
        "to it, with a warning at start)",
    )
    robo_pids: int = Field(
        default=128,
        ge=1,
        description="processes and threads of one ROBO controller (numerical libraries start "
        "threads: leave headroom); server cap 512 (a larger value is lowered to it, with a "
        "warning at start)",
    )
    robo_cpus: float = Field(
        default=1.0,
        ge=MIN_CPUS,
        allow_inf_nan=False,
        description="CPUs of one ROBO controller (CFS quota per 10 ms period); at least 0.1, the "
        "smallest quota the Docker runner sets; server cap 2.0 (a larger value is lowered to "
        "it, with a warning at start)",
    )
    robo_tmp_bytes: int = Field(
        default=32 << 20,
        ge=1,
        description="size of a ROBO controller's /tmp, a tmpfs (0 would mean unbounded to tmpfs, "
        "so it is refused); server cap 268435456 (a larger value is lowered to it, with a "
        "warning at start)",
    )
    robo_shm_bytes: int = Field(
        default=16 << 20,
        ge=1,
        description="size of a ROBO controller's /dev/shm (0 would mean the engine's default, so "
        "it is refused); server cap 67108864 (a larger value is lowered to it, with a warning "
        "at start)",
    )
    reserved_cores: str = Field(
        default="auto",
        description="cores reserved for timed ROBO episodes, host-wide: each episode (one "
        "controller container and the harness process driving it) takes one of them from a "
        "lock file per core under core_lock_dir and waits while all are taken, whichever worker "
        "process or `lbd score robo` asks. auto: every online core but cpu 0 where there are "
        "more than two, every core otherwise; none: no reservation (episodes unpinned); or a "
        "cpu list such as 1-3. The API, CHEM scoring and the workers' bookkeeping run on the "
        "other cores where there are any. Give every process on one host the same value",
    )
    core_lock_dir: Path = Field(
        default=Path("/run/lbd-cores"),
        description="the host-wide directory of the reserved cores' lock files (created "
        "world-writable; compose workers bind-mount the host's, deploy/host-setup.sh makes it)",
    )
    runner_allowlist: Path | None = Field(
        default=None,
        description="the organizer's image allowlist: a JSON file adding to the competition's "
        "image policy (its bundle's robo/images.json; lbd2021: the 2021 images, any other name "
        "runs on lbd-runner:2021 with a warning) and our built-in names (lbd-runner:current, "
        ":latest, :2021, :r; python:3.6-3.9 -> 2021; python:3.10 and later -> current; r-base, "
        'rocker/r-ver -> r), e.g. `{"images": {"acme/robo:*": "current"}, "default_profile": '
        '"current", "unknown_images": {"action": "refuse"}}` (fnmatch patterns, checked first; '
        "profiles current, 2021, r or an imported one; default_profile: for uploads without "
        "metadata; unknown_images: run on a profile with a warning, or refuse). `lbd runner "
        "import` records imported images in it (`imported`). Read at start: a missing or broken "
        "file stops lbd serve and lbd worker. Uploads are checked against it and workers "
        "resolve images with it, so give the API and every worker the same file",
    )

    @field_validator("reserved_cores")
    @classmethod
    def _cores_parse(cls, value: str) -> str:
        from sandbox.cores import CorePlan

        CorePlan.from_setting(value)  # a ValueError names what is wrong
        return value

    def core_plan(self) -> CorePlan:
        """The reserved cores of this host (:mod:`sandbox.cores`)."""
        from sandbox.cores import CorePlan

        return CorePlan.from_setting(self.reserved_cores, self.core_lock_dir)

    @field_validator("runner_allowlist")
    @classmethod
    def _allowlist_loads(cls, path: Path | None) -> Path | None:
        """A missing or broken file refuses the settings (with every other refused value)."""
        if path is not None:
            _load_allowlist(path, named=False)  # load_settings names the variable
        return path

    @model_validator(mode="after")
    def _numerics_are_the_pinned_ones(self) -> Settings:
        """The BLAS pin was applied from the environment when simulators was imported; a value
        given another way (a constructor argument) could not take effect, so it is refused."""
        pinned = blas.pinned_environment()
        wanted = {
            "OPENBLAS_CORETYPE": self.openblas_coretype,
            "OPENBLAS_L2_SIZE": str(self.openblas_l2_size),
        }
        if pinned and pinned != wanted:
            raise ValueError(
                f"openblas settings {wanted} differ from the pin this process applied {pinned}: "
                f"set {blas.CORETYPE_SETTING} / {blas.L2_SIZE_SETTING} in the environment"
            )
        return self

    @model_validator(mode="after")
    def _lease_outlasts_heartbeats(self) -> Settings:
        """A lease renewed less than twice per lifetime lapses at the first late heartbeat."""
        if self.lease_seconds < 2 * self.heartbeat_seconds:
            raise ValueError(
                f"LBD_LEASE_SECONDS={self.lease_seconds:g} must be at least twice "
                f"LBD_HEARTBEAT_SECONDS={self.heartbeat_seconds:g}: a claim would lapse "
                "whenever one renewal is late"
            )
        return self

    @model_validator(mode="after")
    def _keep_allowlist(self) -> Settings:
        """Keep what the file holds now, so every check of this process uses the same list."""
        if self.runner_allowlist is not None:
            self._allowlist = (self.runner_allowlist, _load_allowlist(self.runner_allowlist))
        return self

    def image_allowlist(self) -> ImageAllowlist:
        """The allowlist of ``runner_allowlist`` (read once, at start), else the default one."""
        if self.runner_allowlist is None:
            from sandbox.images import ImageAllowlist

            return ImageAllowlist.default()
        cached = self._allowlist
        if cached is None or cached[0] != self.runner_allowlist:  # a model_copy changed the path
            cached = self._allowlist = (
                self.runner_allowlist,
                _load_allowlist(self.runner_allowlist),
            )
        return cached[1]

    def robo_limits(self) -> ResourceLimits:
        """The limits every ROBO controller of this process runs under: the ``robo_*`` settings
        (the sandbox's defaults for the rest), each no larger than the sandbox's server cap."""
        from sandbox.runners.base import SERVER_CAPS

        return self._configured_robo_limits().capped(SERVER_CAPS)

    def robo_limit_warnings(self) -> list[str]:
        """One sentence per ``robo_*`` setting above the sandbox's server cap (lowered to it)."""
        from sandbox.runners.base import SERVER_CAPS

        configured = self._configured_robo_limits()
        out = []
        for setting, limit in ROBO_LIMIT_SETTINGS.items():
            value, cap = getattr(configured, limit), getattr(SERVER_CAPS, limit)
            if value > cap:
                out.append(
                    f"LBD_{setting.upper()}={value} is above the server cap {cap}: ROBO "
                    f"controllers run with {cap}"
                )
        return out

    def _configured_robo_limits(self) -> ResourceLimits:
        from sandbox.runners.base import ResourceLimits

        return ResourceLimits(
            **{limit: getattr(self, setting) for setting, limit in ROBO_LIMIT_SETTINGS.items()}
        )

    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'lbd.sqlite3').resolve()}"

    def resolved_bundle_path(self) -> Path:
        if self.bundle_path is not None:
            return self.bundle_path
        from simulators.bundle import default_bundle_path

        return default_bundle_path()


def _load_allowlist(path: Path, *, named: bool = True) -> ImageAllowlist:
    """The allowlist in ``path``, or a ValueError saying what is wrong with the file (``named``:
    starting with ``LBD_RUNNER_ALLOWLIST=path``)."""
    from sandbox.images import ImageAllowlist

    where = f"LBD_RUNNER_ALLOWLIST={path}: " if named else ""
    try:
        allowlist = ImageAllowlist.from_file(path)
        unknown = set(json.loads(path.read_text(encoding="utf-8"))) - _ALLOWLIST_KEYS
    except OSError as exc:
        raise ValueError(f"{where}cannot read the file ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{where}not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
    except (ValueError, TypeError, AttributeError) as exc:
        raise ValueError(f"{where}{str(exc).removeprefix(f'{path}: ')}") from None
    if unknown:
        raise ValueError(
            f"{where}unknown key(s) {sorted(unknown)}; an allowlist file holds "
            f"{sorted(_ALLOWLIST_KEYS)}"
        )
    return allowlist


class SettingsError(ValueError):
    """Settings a process must not start with: one line per problem, naming its variable."""


def load_settings(**overrides: Any) -> Settings:
    """:class:`Settings` from the environment and ``overrides`` (command-line options; one left
    ``None`` keeps the environment's value), or a :class:`SettingsError` whose lines name each
    refused ``LBD_*`` variable and why."""
    try:
        return Settings(**{name: value for name, value in overrides.items() if value is not None})
    except ValidationError as exc:
        lines = []
        for error in exc.errors():
            message = str(error["msg"]).removeprefix("Value error, ")
            if error["loc"]:
                variable = f"LBD_{str(error['loc'][0]).upper()}"
                message = f"{variable}={error.get('input')!r}: {message}"
            lines.append(message)
        raise SettingsError("\n".join(lines)) from None


class ClientSettings(BaseSettings):
    """What the people-facing commands (``lbd submit``, ``status``, ``leaderboard``, ``rerun``,
    ``publish``) need to reach a server: ``LBD_URL``, ``LBD_TOKEN``, ``LBD_COMPETITION``.

    They talk to the HTTP API only, from any machine; they never read the server's settings.
    """

    model_config = SettingsConfigDict(env_prefix="LBD_", extra="ignore")

    url: str = Field(default="http://127.0.0.1:8000", description="the server's base URL")
    token: str | None = Field(default=None, description="your API token (lbd_...)")
    competition: str | None = Field(
        default=None, description="competition slug; default: the server's only competition"
    )
    timeout_seconds: float = Field(default=120.0, gt=0, description="per HTTP request")

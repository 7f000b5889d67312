"""Everything the evaluate step needs to know about one evaluation, read from the database at
claim time so that evaluating needs no database access at all."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sandbox.runners.names import RunnerName as RunnerName

if TYPE_CHECKING:
    from sandbox.cores import CorePlan
    from sandbox.images import ImageAllowlist


@dataclass(frozen=True)
class EvaluationJob:
    evaluation_id: int
    submission_id: int
    track: str  # "chem" | "robo"
    phase: str  # "validation" | "final"
    filename: str
    sha256: str
    blob_path: Path
    bundle_path: Path
    bundle_checksum: str
    evaluator_version: str
    budgets: dict[str, Any] = field(default_factory=dict)
    limits: dict[str, Any] = field(default_factory=dict)
    runner: RunnerName | None = None  # ROBO only: how controllers run on this worker
    jobs: int = 1
    keep_curves: bool = True
    log_tail_bytes: int = 8192
    #: ROBO only: the controller's limits (``ResourceLimits`` fields) from the worker's settings;
    #: empty: the sandbox's defaults
    robo_limits: dict[str, Any] = field(default_factory=dict)
    #: ROBO only: the organizer's image allowlist of the worker's settings; None: the default
    image_allowlist: ImageAllowlist | None = None
    #: ROBO only: the container runtime (e.g. runsc for gVisor); None: the engine's default
    robo_runtime: str | None = None
    #: ROBO only: the host's reserved cores (``sandbox.cores.CorePlan``) of the worker's settings;
    #: None: the default plan
    cores: CorePlan | None = None
    worker_id: str = ""
    attempt: int = 1

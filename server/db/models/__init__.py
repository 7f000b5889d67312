"""All tables; importing this package registers every model on ``Base.metadata``."""

from server.db.models.accounts import ApiToken, Role, Team, User, WebSession
from server.db.models.audit import AuditEvent
from server.db.models.blobs import StoredBlob
from server.db.models.boards import BoardGeneration
from server.db.models.competition import (
    Competition,
    Counting,
    Phase,
    QuotaCounter,
    Track,
    Visibility,
)
from server.db.models.results import ItemResult, PlotImage, SystemResult
from server.db.models.submissions import (
    ACTIVE_STATES,
    Evaluation,
    EvaluationState,
    ResultSet,
    Submission,
)
from server.db.models.workers import WorkerRecord

__all__ = [
    "ACTIVE_STATES",
    "ApiToken",
    "AuditEvent",
    "BoardGeneration",
    "Competition",
    "Counting",
    "Evaluation",
    "EvaluationState",
    "ItemResult",
    "Phase",
    "PlotImage",
    "QuotaCounter",
    "ResultSet",
    "Role",
    "StoredBlob",
    "Submission",
    "SystemResult",
    "Team",
    "Track",
    "User",
    "Visibility",
    "WebSession",
    "WorkerRecord",
]

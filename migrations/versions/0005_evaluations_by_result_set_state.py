"""An index of evaluations by (result set, state): every upload asks whether a rerun of its
phase is still in progress (it is then evaluated into it too), and the pages count a set's
unfinished evaluations.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-20 11:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("evaluations", schema=None) as batch_op:
        batch_op.create_index(
            "ix_evaluations_result_set_state", ["result_set_id", "state"], unique=False
        )


def downgrade() -> None:
    with op.batch_alter_table("evaluations", schema=None) as batch_op:
        batch_op.drop_index("ix_evaluations_result_set_state")

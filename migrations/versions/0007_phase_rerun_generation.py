"""A per-phase rerun generation: rerun creation and promotion bump it under the phase row's
lock, and an upload's one-statement accept (PostgreSQL) checks it on the row it locks, so an
upload racing a rerun falls back to the transaction path instead of missing the rerun's set.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-20 03:30:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("phases", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("rerun_generation", sa.Integer(), server_default="0", nullable=False)
        )


def downgrade() -> None:
    with op.batch_alter_table("phases", schema=None) as batch_op:
        batch_op.drop_column("rerun_generation")

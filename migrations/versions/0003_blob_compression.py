"""PostgreSQL: compress submission bytes with lz4 instead of pglz (several times faster for the
same order of saving; CSVs shrink about 3x), or, where the server lacks lz4, store them
uncompressed; either way the upload no longer pays pglz's CPU in its transaction. No schema
change on SQLite (which never compresses) and nothing the models describe.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-12 14:52:00
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

LZ4_OR_EXTERNAL = """
DO $$
BEGIN
    ALTER TABLE blobs ALTER COLUMN data SET COMPRESSION lz4;
EXCEPTION WHEN OTHERS THEN
    ALTER TABLE blobs ALTER COLUMN data SET STORAGE EXTERNAL;
END
$$;
"""


def upgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute(LZ4_OR_EXTERNAL)


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("ALTER TABLE blobs ALTER COLUMN data SET COMPRESSION pglz")
        op.execute("ALTER TABLE blobs ALTER COLUMN data SET STORAGE EXTENDED")

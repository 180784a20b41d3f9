"""Each scan's largest flank wear, for a tool's wear across its regrinds.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-22
"""
import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("scans") as batch:
        batch.add_column(sa.Column("wear_mm", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("scans") as batch:
        batch.drop_column("wear_mm")

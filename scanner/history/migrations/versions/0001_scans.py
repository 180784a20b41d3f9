"""The scans table.

Revision ID: 0001
Revises:
Create Date: 2026-12-22
"""
import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "scans",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("station", sa.String(200), nullable=False),
        sa.Column("scan_seq", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("started_utc", sa.DateTime(timezone=True), nullable=False),
        sa.Column("duration_s", sa.Float(), nullable=False),
        sa.Column("outcome", sa.String(16), nullable=False),
        sa.Column("fault_code", sa.Integer(), nullable=False),
        sa.Column("fault_message", sa.Text(), nullable=False),
        sa.Column("tool_id", sa.String(200), nullable=True),
        sa.Column("profile_number", sa.Integer(), nullable=False),
        sa.Column("family", sa.String(200), nullable=True),
        sa.Column("strategy", sa.String(32), nullable=True),
        sa.Column("head_serial", sa.String(100), nullable=True),
        sa.Column("calibration", sa.String(500), nullable=True),
        sa.Column("software_version", sa.String(50), nullable=False),
        sa.Column("recording", sa.Text(), nullable=True),
        sa.Column("recording_deleted_utc", sa.DateTime(timezone=True), nullable=True),
        sa.Column("result", sa.Text(), nullable=True),
        sa.Column("flutes", sa.Integer(), nullable=True),
        sa.Column("diameter_mm", sa.Float(), nullable=True),
        sa.Column("runout_mm", sa.Float(), nullable=True),
        sa.Column("helix_deg", sa.Float(), nullable=True),
        sa.Column("warnings", sa.Integer(), nullable=False),
    )
    for col in ("name", "started_utc", "tool_id", "family"):
        op.create_index(f"ix_scans_{col}", "scans", [col])


def downgrade() -> None:
    op.drop_table("scans")

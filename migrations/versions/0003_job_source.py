"""A job made from another job: a remix (its rig animated again) or a correction (its drawing
rigged again from a corrected mask or joints).

Revision ID: 0003_job_source
Revises: 0002_attempt_leases
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003_job_source"
down_revision = "0002_attempt_leases"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        # No foreign key: the source may be deleted (retention) while its remixes live on.
        batch.add_column(sa.Column("source_job_id", sa.Uuid(), nullable=True))
        batch.add_column(sa.Column("mode", sa.String(16), nullable=False, server_default="new"))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("mode")
        batch.drop_column("source_job_id")

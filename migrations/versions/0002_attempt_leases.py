"""Stage attempts carry their own lease: the token of the delivery running them and when it lapses.

The sweeper finds attempts whose worker stopped renewing (a lost host) from these columns, and a
delivery commits its artifacts only while its attempt still holds the token (a fence).

Revision ID: 0002_attempt_leases
Revises: 0001_job_store
Create Date: 2026-12-16
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002_attempt_leases"
down_revision = "0001_job_store"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("stage_runs") as batch:
        batch.add_column(sa.Column("lease_token", sa.String(64), nullable=True))
        batch.add_column(sa.Column("lease_expires_at", sa.DateTime(), nullable=True))
    op.create_index("ix_stage_runs_outcome_lease", "stage_runs", ["outcome", "lease_expires_at"])


def downgrade() -> None:
    op.drop_index("ix_stage_runs_outcome_lease", table_name="stage_runs")
    with op.batch_alter_table("stage_runs") as batch:
        batch.drop_column("lease_expires_at")
        batch.drop_column("lease_token")

"""Variant jobs: ``jobs.parent_id`` (the job whose stored analysis a variant reuses);
``jobs.stage`` widened to 128 characters (progress labels with sub-steps such as
``reconstruct: faceted judge merged coplanar faces`` overflowed 32 on PostgreSQL).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # No foreign key: deleting a parent must neither cascade to its variants nor be
    # refused because of them (a variant that has not run yet then fails
    # ``parent_state_missing``).
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("parent_id", sa.String(32), nullable=True))
        batch.create_index("ix_jobs_parent_id", ["parent_id"])
        batch.alter_column("stage", type_=sa.String(128), existing_type=sa.String(32),
                           existing_nullable=True)


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.alter_column("stage", type_=sa.String(32), existing_type=sa.String(128),
                           existing_nullable=True)
        batch.drop_index("ix_jobs_parent_id")
        batch.drop_column("parent_id")

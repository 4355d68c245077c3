"""Per-key webhook secrets: ``api_keys.webhook_secret`` (the HMAC key of the webhooks of
that key's jobs; NULL: the service-wide ``TO2CAD_WEBHOOK_SECRET``) and ``jobs.key_id``
(the key that submitted the job, so its deliveries are signed with that key's secret).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-21
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("api_keys") as batch:
        batch.add_column(sa.Column("webhook_secret", sa.Text(), nullable=True))
    with op.batch_alter_table("jobs") as batch:
        # no foreign key: keys are revoked, never deleted, and a job outlives nothing
        batch.add_column(sa.Column("key_id", sa.String(16), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("key_id")
    with op.batch_alter_table("api_keys") as batch:
        batch.drop_column("webhook_secret")

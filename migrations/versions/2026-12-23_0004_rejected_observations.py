"""Why fusion rejected an observation, so that an upload's state can say it.

Before, an upload was reported ``fused`` once fusion had looked at all its observations, even when
it had rejected every one of them (too short, off the road, a duplicate ...): the vehicle was never
told its data was discarded. With the reason kept per observation, an upload all of whose
observations were rejected is ``failed`` with the first reason, and one that lost some is ``fused``
with a count and the first reason. A nullable column without a default: no table rewrite.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-23 19:30:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("observations", sa.Column("rejected_reason", sa.Text(), nullable=True))


def downgrade() -> None:
    op.drop_column("observations", "rejected_reason")

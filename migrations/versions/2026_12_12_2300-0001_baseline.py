"""Baseline: an empty schema, so every database is stamped from the start.

Revision ID: 0001
Revises:
Create Date: 2026-12-12 23:00:00
"""

from collections.abc import Sequence

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """The core tables arrive with issue 5."""


def downgrade() -> None:
    """Nothing to undo."""

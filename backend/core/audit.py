"""Writing the append-only, hash-chained audit log (the chain: backend.models.audit_chain)."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from backend.models import AuditEvent


def audit(
    db: Session,
    *,
    user_id: int | None,
    action: str,
    resource_type: str,
    resource_id: str | None = None,
    outcome: str = "ok",
    client_addr: str | None = None,
    detail: dict[str, Any] | None = None,
) -> None:
    """Add an audit row to ``db`` (committed with the caller's transaction).

    The caller's pending changes are flushed first, so that at commit the audit row is the only
    thing left to write: the append lock it takes (PostgreSQL) is then held only from that row's
    insert to the commit, and never while waiting for another row's lock."""
    db.flush()
    db.add(
        AuditEvent(
            user_id=user_id,
            action=action,
            resource_type=resource_type,
            resource_id=resource_id,
            outcome=outcome,
            client_addr=client_addr,
            detail=detail or {},
        )
    )

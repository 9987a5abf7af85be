"""Writing the append-only, hash-chained audit log (the chain: backend.models.audit_chain)."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from backend.models.audit_chain import append

#: the actions that only read: a request's transaction of one of them writes nothing but its
#: audit row, committed without waiting for the disk (backend.core.db.relax_commit)
READ_ACTIONS = frozenset({"read", "list", "view", "watch", "read_changes", "export"})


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
    """Write an audit row in ``db``'s transaction (committed with the caller's transaction:
    call this last, just before the commit).

    The caller's pending changes are flushed first, so that the audit row is the last thing
    written: the append lock it takes is then held only from that row's insert to the commit,
    and never while waiting for another row's lock. The row is one Core insert, chained by
    :func:`backend.models.audit_chain.append`."""
    db.flush()
    append(
        db.connection(),
        user_id=user_id,
        action=action,
        resource_type=resource_type,
        resource_id=resource_id,
        outcome=outcome,
        client_addr=client_addr,
        detail=detail or {},
    )

"""Domain errors raised by services; one handler in ``backend.main`` maps them to HTTP."""


class NotFoundError(LookupError):
    """No such record, or not one the user may see (both answer 404)."""


class ConflictError(ValueError):
    """The request conflicts with the stored state (duplicate MRN, a running session...)."""


class ForbiddenError(PermissionError):
    """The user may see the record but not do this to it (403)."""

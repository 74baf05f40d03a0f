"""Every exception the service raises on purpose, in one place."""

from __future__ import annotations


class ServiceError(Exception):
    """Base of the service's own errors."""


class NotFound(ServiceError):
    """An id that names no row (HTTP 404)."""

    def __init__(self, what: str, ident: object, why: str | None = None) -> None:
        super().__init__(f"{what} {ident} not found" + (f": {why}" if why else ""))
        self.what = what
        self.ident = ident


class Conflict(ServiceError):
    """A request that the row's current state does not allow (HTTP 409)."""


class InvalidRequest(ServiceError):
    """A request body that validates as JSON but not as work (HTTP 422), naming the field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class ExecutorError(ServiceError):
    """An executor that cannot start (for example Ray missing or unreachable)."""

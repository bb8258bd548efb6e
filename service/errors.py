"""Domain errors and the one map from them to HTTP statuses."""

from __future__ import annotations

from typing import Any


class DomainError(Exception):
    """An error the user can act on; carries an HTTP status and a stable code."""

    status = 400
    code = "bad_request"

    def __init__(self, message: str, *, field: str | None = None, **details: Any) -> None:
        super().__init__(message)
        self.message = message
        self.field = field
        self.details = details

    def body(self) -> dict[str, Any]:
        """The stable error body: {"error": {"code", "message", "field"?, ...}}."""
        err: dict[str, Any] = {"code": self.code, "message": self.message}
        if self.field is not None:
            err["field"] = self.field
        err.update(self.details)
        return {"error": err}


class NotFound(DomainError):
    status = 404
    code = "not_found"


class InvalidInput(DomainError):
    status = 422
    code = "invalid_input"


class NotConnected(DomainError):
    """Start and destination lie in different components of the navigation graph."""

    status = 422
    code = "not_connected"


class Conflict(DomainError):
    status = 409
    code = "conflict"


class Unauthorized(DomainError):
    status = 401
    code = "unauthorized"


class Forbidden(DomainError):
    """The service's database role may not do this (e.g. a write through a read-only role)."""

    status = 403
    code = "forbidden"


class InvalidJson(DomainError):
    """A body that is not JSON (syntax, encoding, unrepresentable numbers): line and column."""

    status = 400
    code = "invalid_json"


class PayloadTooLarge(DomainError):
    status = 413
    code = "payload_too_large"


class UnsupportedMediaType(DomainError):
    status = 415
    code = "unsupported_media_type"


class Unavailable(DomainError):
    """The database is unreachable, overloaded, or a statement timed out."""

    status = 503
    code = "unavailable"


class SchemaOutdated(Unavailable):
    """The database's schema is not the one this code needs (not migrated, older, or its
    views and functions gone): `iia migrate` mends it."""

    code = "schema_outdated"


class DeadlineExceeded(Unavailable):
    """A request ran past its deadline (`IIA_ROUTE_DEADLINE_S`, …); says what was exceeded."""

    code = "deadline_exceeded"


class LoadError(InvalidInput):
    """A file could not be loaded; names the file, the line or record, and the reason."""

    code = "load_error"

    def __init__(
        self,
        file: str,
        reason: str,
        *,
        line: int | None = None,
        record: str | None = None,
        field: str | None = None,
    ) -> None:
        where = file
        if line is not None:
            where += f":{line}"
        if record is not None:
            where += f" ({record})"
        if field is not None:
            reason = f"field {field!r}: {reason}"
        super().__init__(f"{where}: {reason}", file=file, line=line, record=record)
        self.field = field
        self.file = file
        self.line = line
        self.record = record
        self.reason = reason

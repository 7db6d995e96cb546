"""The one error tree of satcompass.

Every error a part of the program raises on purpose, for a caller to act on, is one of these:

* SatcompassError           base; ``message`` (one line, for people), ``field`` (the input at
  |                         fault, or None) and ``error`` (a stable key, the JSON ``error``)
  x Invalid                 bad input: a value out of range, a missing reason; names the field
  |  + ActionInvalid        (app/engine) the engine refuses an operator action's values
  x Conflict                the request does not fit the current state (a finished survey, a
  |  + ActionConflict       proposal already applied, no valid heading to measure with)
  x NotFound                an unknown id, or a part that does not exist in this mode
  x Unavailable             a part that is needed is down: the store, the runtime
  x StoreError              (app/store) a store operation failed; ``kind`` says how:
  |                         locked, full, readonly, corrupt, cantopen, io, schema, error (the
  |                         store is failing) or not_found, conflict, invalid (a refusal the
  |                         store made on purpose); :func:`from_store` turns it into one of
  |                         the four above
  x ApiError                the faces refuse the caller
     + Unauthorized         no, or unknown, credentials
     + Forbidden            the role or scope is too low
        · CsrfRefused       a session's form or request without its CSRF token

* ActionError               (app/engine) the base of the engine's refusals: also a
                            SatcompassError, with the engine's own stable ``code``

What an error means over HTTP is decided in ONE place, the table in the faces' error handler
(``app/faces/errors.py``: Invalid 422, Conflict 409, NotFound 404, Unavailable 503,
Unauthorized 401, Forbidden 403); nothing here knows about HTTP. A ``StoreError`` has no
status of its own: a caller that meets one says what it means (:func:`from_store`, or
:func:`store_unavailable` for a store that failed under a read or a write).

This module imports nothing but the standard library, so the pure core (app/engine, app/nmea,
app/geodesy) may raise from this tree without importing the I/O shell or the faces.
"""

from __future__ import annotations

from typing import ClassVar

__all__ = [
    "ApiError",
    "Conflict",
    "CsrfRefused",
    "Forbidden",
    "Invalid",
    "NotFound",
    "SatcompassError",
    "StoreError",
    "Unauthorized",
    "Unavailable",
    "from_store",
    "is_refusal",
    "store_unavailable",
]


class SatcompassError(Exception):
    """Base of the tree. ``message`` is one line for people; ``field`` names the input at
    fault (or None); ``error`` is the stable key a face answers with."""

    error: ClassVar[str] = "error"

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class Invalid(SatcompassError):
    """Bad input; ``field`` names it."""

    error = "invalid"


class Conflict(SatcompassError):
    """The request does not fit the current state."""

    error = "conflict"


class NotFound(SatcompassError):
    """No such thing (an unknown id, or a part that does not exist in this mode)."""

    error = "not_found"


class Unavailable(SatcompassError):
    """A part that is needed is down (the store, the runtime)."""

    error = "unavailable"


class StoreError(SatcompassError):
    """A store operation failed. ``kind`` says how; the message is one line, for people."""

    def __init__(self, message: str, kind: str = "error") -> None:
        super().__init__(message)
        self.kind = kind


class ApiError(SatcompassError):
    """The faces refuse the caller (credentials, role, CSRF)."""


class Unauthorized(ApiError):
    """No, or unknown, credentials."""

    error = "unauthorized"


class Forbidden(ApiError):
    """The caller's role or scope is too low for the request."""

    error = "forbidden"


class CsrfRefused(Forbidden):
    """A session's state-changing request without its CSRF token (or with a wrong one)."""

    error = "csrf"


# the kinds of StoreError the store raises on purpose, and what each means to a caller
_REFUSALS: dict[str, type[SatcompassError]] = {
    "not_found": NotFound,
    "conflict": Conflict,
    "invalid": Invalid,
}


def is_refusal(e: StoreError) -> bool:
    """True for a refusal the store made on purpose (not a failing store)."""
    return e.kind in _REFUSALS


def from_store(e: StoreError) -> SatcompassError:
    """A store refusal as NotFound, Conflict or Invalid; any other failure as Unavailable."""
    cls = _REFUSALS.get(e.kind)
    if cls is not None:
        return cls(str(e))
    return store_unavailable(e)


def store_unavailable(e: StoreError, prefix: str = "store") -> Unavailable:
    """A store that failed, whatever the kind: ``Unavailable("<prefix>: <message>")``."""
    return Unavailable(f"{prefix}: {e}")

"""What the faces (app/api, app/web, app/fleet) may ask of the runtime: :class:`Service`.

The faces are typed against this protocol, not against :class:`app.runtime.Runtime`: its
queries and commands answer the shapes of app/runtime/models.py and raise the errors of
app/errors.py. Nothing here reaches the store: a face that needs a stored row asks the service,
which reads it (app/runtime/service.py). ``service_of`` gives the one service of the app a
request came to.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

from app.runtime.models import (
    ActionAnswer,
    Deviation,
    DeviationReset,
    Heading,
    Page,
    Ready,
    Row,
    Settings,
    SimAnswer,
    Snapshot,
    Status,
)

if TYPE_CHECKING:
    from starlette.requests import HTTPConnection

    from app.broadcast import Subscription
    from app.fieldwork import FieldWork
    from app.runtime.accounts import Accounts


class Service(Protocol):
    """The runtime as the faces see it."""

    @property
    def accounts(self) -> Accounts: ...  # users, sessions, tokens (blocking: a worker thread)

    @property
    def fieldwork(self) -> FieldWork | None: ...  # None until the runtime has started

    @property
    def simulating(self) -> bool: ...  # the demo controls exist (simulate mode)

    # ---------------------------------------------------------------------------- queries

    def heading(self) -> Heading: ...

    def status(self) -> Status: ...

    def ready(self) -> tuple[bool, Ready]: ...

    def metrics_text(self, *, full: bool = True) -> str: ...

    def corrections(
        self,
        *,
        limit: int = 50,
        offset: int = 0,
        since: float | None = None,
        until: float | None = None,
        status: str | None = None,
    ) -> Page: ...

    def correction(self, correction_id: int) -> Row | None: ...

    def actions(
        self,
        *,
        limit: int = 50,
        offset: int = 0,
        since: float | None = None,
        until: float | None = None,
    ) -> Page: ...

    def satellites(self) -> list[Snapshot]: ...

    def settings(self) -> Settings: ...

    def deviation(self, step_deg: float = 5.0) -> Deviation: ...

    def sim_status(self) -> Snapshot: ...

    # ---------------------------------------------------------------------------- streams

    def subscribe(self, kinds: list[str] | None = None) -> Subscription: ...

    def monitor(self, source_name: str) -> Subscription: ...

    # ---------------------------------------------------------------------------- commands

    async def accept(
        self, proposal_id: int, author: str, remote: str | None, role: str | None = None
    ) -> ActionAnswer: ...

    async def reject(
        self,
        proposal_id: int,
        author: str,
        reason: str,
        remote: str | None,
        role: str | None = None,
    ) -> ActionAnswer: ...

    async def override(
        self,
        value_deg: float,
        author: str,
        reason: str,
        remote: str | None,
        role: str | None = None,
    ) -> ActionAnswer: ...

    async def clear(
        self, author: str, reason: str | None, remote: str | None, role: str | None = None
    ) -> ActionAnswer: ...

    async def ack_alarm(
        self, alarm: str, author: str, remote: str | None, role: str | None = None
    ) -> ActionAnswer: ...

    async def put_settings(
        self, changes: dict[str, Any], author: str, remote: str | None, role: str | None = None
    ) -> Settings: ...

    async def sim_action(
        self, what: str, author: str, remote: str | None, role: str | None = None, **params: Any
    ) -> SimAnswer: ...

    async def deviation_reset(
        self, reason: str, author: str, remote: str | None, role: str | None = None
    ) -> DeviationReset: ...


def service_of(conn: HTTPConnection) -> Service:
    """The service of the app a request (or a WebSocket) came to."""
    service: Service = conn.app.state.runtime
    return service


def service_of_app(app: Any) -> Service:
    """The service of an app (``app.state.runtime``)."""
    service: Service = app.state.runtime
    return service

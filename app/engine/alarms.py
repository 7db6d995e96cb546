"""The alarms part of the engine: raised, acknowledged, cleared.

Owns the active alarms (:class:`_Alarm`, by key). A latched alarm (:data:`LATCHED_ALARMS`)
stays until an operator acknowledges it; a condition alarm ends when its condition is seen to
end (acknowledging it records who saw it).

A mixin of :class:`app.engine.core.Engine`: what it uses of the other parts is declared at the
end of the class, under ``TYPE_CHECKING``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from app.engine import evidence as _evidence
from app.engine.config import LATCHED_ALARMS, EngineConfig, _alarm_text
from app.engine.events import AlarmCleared, AlarmRaised, Event


@dataclass(slots=True)
class _Alarm:
    key: str
    t: float
    message: str
    acknowledged: bool = False
    acknowledged_by: str | None = None


class AlarmsPart:
    """The active alarms (a part of :class:`Engine`)."""

    _alarms: dict[str, _Alarm]

    def _init_alarms(self) -> None:
        self._alarms = {}

    def _raise(self, t: float, key: str, events: list[Event], detail: str | None = None) -> None:
        if key in self._alarms and key not in LATCHED_ALARMS:
            return
        message = _evidence.alarm_message(_alarm_text(key, self.config), key, detail)
        existing = self._alarms.get(key)
        if existing is not None and existing.message == message:
            return
        self._alarms[key] = _Alarm(key, t, message)
        events.append(AlarmRaised(t, key, message, key in LATCHED_ALARMS))

    def _alarm_off(self, t: float, key: str, events: list[Event]) -> None:
        if key in self._alarms and key not in LATCHED_ALARMS:
            self._clear_alarm(t, key, "condition ended", None, events)

    def _clear_alarm(
        self, t: float, key: str, reason: str, author: str | None, events: list[Event]
    ) -> None:
        if self._alarms.pop(key, None) is not None:
            events.append(AlarmCleared(t, key, reason, author))

    def _alarms_off(self, t: float, events: list[Event]) -> None:
        """The ACU is not (usably) tracking: its satellite/elevation/fix alarms end."""
        if self._alarms:
            for key in ("wrong_satellite", "elevation_mismatch", "no_fix"):
                self._alarm_off(t, key, events)

    def restore_alarm(self, key: str, t: float, message: str) -> list[Event]:
        """Restore an alarm that was neither acknowledged nor cleared before a restart: active
        again, unacknowledged (a latched one until an operator acknowledges it, the others
        until their condition is seen to end). No AlarmRaised: it was raised and stored
        already."""
        if not isinstance(key, str) or not key:
            raise ValueError("an alarm needs a key")
        self._alarms[key] = _Alarm(key, float(t), str(message))
        events: list[Event] = []
        self._update(self._t if self._t is not None else float(t), events)
        return events

    def _alarms_list(self) -> tuple[dict[str, Any], ...]:
        """The active alarms, for the snapshot."""
        return tuple(
            {
                "alarm": al.key,
                "t": al.t,
                "message": al.message,
                "latched": al.key in LATCHED_ALARMS,
                "acknowledged": al.acknowledged,
                "acknowledged_by": al.acknowledged_by,
            }
            for al in self._alarms.values()
        )

    if TYPE_CHECKING:  # of the other parts (they own it)
        _t: float | None
        config: EngineConfig

        def _update(self, t: float, events: list[Event]) -> None: ...

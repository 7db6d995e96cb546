"""The one place that wires things: sources -> engine -> store, outputs and live broadcast.

Theory of operation
-------------------
Everything runs on one asyncio event loop, and nothing on the heading path ever waits:

* **In.** Each device source (app/devices) calls :meth:`Runtime._on_received` for every line it
  frames, on the loop. The line goes straight into the engine (sans-I/O, microseconds), so a
  compass sentence becomes a corrected heading with no queue hop.
* **Out.** The engine's events are handled at once (``dispatch``: one table, event type →
  handler): a heading goes to every output consumer (non-blocking sends; app/outputs) and to
  the broadcast hub (coalesced per client; app/broadcast); proposals, corrections, alarms and
  operator actions are queued for the store.
* **Store.** One writer thread owns the SQLite connection's writes (``writer``); the loop
  hands it work and never waits for it — except an operator's action, whose HTTP answer waits
  until the action is durably committed (that is what "acknowledged" means). A failing store
  (locked, full, read-only) is counted, reported in /status and /readyz, and never stops the
  heading output. An action's record and the state change it makes (the override's row, the
  proposal it accepts, the alarm it acknowledges) commit in one transaction, or neither does.
* **Restart.** At start the engine gets back what the store says was in force: the correction
  by the audit trail (``Store.correction_in_force``: the last acknowledged action wins, a clear
  included), as mode E "restored" until the satellite confirms it; the proposal still waiting
  for an operator; the alarms neither acknowledged nor cleared (``Runtime._restore``).
* **Tick.** Each output is ticked when it has something due (a held heading's turn under the
  rate cap, the next keep-alive repeat: ``Output.next_tick_in``), by one loop timer per output,
  not polled; every second the engine gets a clock tick (staleness, silent devices). The status
  is published to stream clients when it changed (at most every ``STATUS_MIN_INTERVAL_S``).
  Nothing is built for the hub that no client takes: with no stream client a compass sample
  costs the engine, the outputs and the listeners only.
* **Deviation.** Every satellite-verified correction (applied, or a confirmation of the one in
  use) is stored as a deviation sample (compass heading, correction) by the writer thread,
  which then refits the curve (app/engine/deviation.py: a few milliseconds for hundreds of
  samples, off the loop) and hands it back to the loop for ``engine.set_deviation``. The
  refit also runs hourly (samples age out after ``deviation_max_age_days``), after a settings
  change and after an operator's reset (``deviation_reset``: every sample excluded, as after a
  compass was moved or replaced), and once at start before the sources start. Nothing of this
  touches the compass path.
* **Clock.** Every timer above goes through ``self._loop`` and every time through
  ``self._clock``. ``satcompass replay`` (app/replay.py) gives the constructor a simulated
  loop driven by the log's time, an :class:`InlineWriter` and a sink for the outputs, and
  feeds records with :meth:`Runtime.feed_at`: the same wiring, run synchronously.

Proposal ids are the engine's; the store keeps them as its row ids, and the engine starts
numbering after the largest id in the store, so an id names one correction for good.

The parts, one job per module
-----------------------------
- ``state``     the options, the parts and the shared state; the timing constants
- ``writer``    the store's writer thread (and the inline writer of a simulated clock)
- ``views``     the typed pictures of the heading, the status and the stored rows
- ``dispatch``  event type → store, outputs and hub, as a table (``ON_EVENT``); the deviation
                samples and refits; the output and status timers
- ``service``   the typed commands and queries both faces call (``models`` has their shapes,
                ``protocol`` the :class:`Service` protocol the faces are typed against)
- ``metrics``   the Prometheus text
- ``wiring``    :class:`Runtime`, the composition root: build, start, stop, the hot path in
"""

from app.runtime.state import (
    DEVIATION_MAX_SAMPLES,
    DEVIATION_MODEL,
    DEVIATION_REFIT_S,
    DEVIATION_SIGN,
    ENGINE_TICK_S,
    OUTPUT_TIMER_SLACK_S,
    POSITION_CACHE_S,
    STATUS_MIN_INTERVAL_S,
)
from app.runtime.wiring import Runtime
from app.runtime.writer import InlineWriter

__all__ = [
    "DEVIATION_MAX_SAMPLES",
    "DEVIATION_MODEL",
    "DEVIATION_REFIT_S",
    "DEVIATION_SIGN",
    "ENGINE_TICK_S",
    "OUTPUT_TIMER_SLACK_S",
    "POSITION_CACHE_S",
    "STATUS_MIN_INTERVAL_S",
    "InlineWriter",
    "Runtime",
]

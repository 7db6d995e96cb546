"""The runtime's state: the construction options, the parts ``start`` builds, and what the
dispatch, the service and the metrics share; and the runtime's timing constants.

:class:`RuntimeState` is the base of the runtime's layers, each in its own module:
``views`` (the typed pictures the faces get) → ``dispatch`` (event type → store, outputs and
hub) → ``service`` (the faces' commands and queries) → ``wiring`` (:class:`Runtime`: build,
start, stop, and the hot path in). ``metrics`` renders the Prometheus text from outside.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

from app.broadcast import Hub
from app.config import Config, OutputConfig
from app.devices import Source
from app.engine import (
    Engine,
    Event,
    HeadingOutput,
)
from app.engine.deviation import DeviationCurve
from app.fieldwork import FieldWork
from app.nmea.sentences import GGA, GLL, GNS, RMC, VTG
from app.outputs import (
    Output,
    Transport,
)
from app.runtime.accounts import Accounts
from app.runtime.writer import _Writer
from app.store import DeviationSample, Store

log = logging.getLogger("satcompass.runtime")

_perf_counter_ns = time.perf_counter_ns
_monotonic = time.monotonic

# an output's timer is armed this much after its tick is due: uvloop's timers count whole
# milliseconds of a clock read at the start of a loop iteration, so they may fire up to ~1.5 ms
# early, and a tick a hair early finds nothing to do (one more wake-up, 1 ms later)
OUTPUT_TIMER_SLACK_S = 0.002
ENGINE_TICK_S = 1.0
STATUS_MIN_INTERVAL_S = 0.5
POSITION_CACHE_S = 0.2
DEVIATION_REFIT_S = 3600.0  # samples age out: refit this often even when none arrive
DEVIATION_MAX_SAMPLES = 5000  # newest first; a year of deployments is a few hundred
DEVIATION_MODEL = "A + B sin c + C cos c + D sin 2c + E cos 2c"
DEVIATION_SIGN = (
    "correction = true heading − compass heading, as a function of the compass heading c "
    "(true-referenced, after variation); corrected heading = c + correction(c)"
)

_PASSTHROUGH_TYPES: dict[type, str] = {GGA: "GGA", RMC: "RMC", VTG: "VTG", GNS: "GNS", GLL: "GLL"}


class RuntimeState:
    """What the runtime holds: its options, its parts (built by ``start``) and the state the
    dispatch, the service and the metrics share."""

    def __init__(
        self,
        config: Config,
        *,
        db_path: str | None = None,
        simulate: str | None = None,
        env: Mapping[str, str] | None = None,
        clock: Callable[[], float] = time.time,
        sim_speed: float = 1.0,
        sim_seed: int = 0,
        scheduler: asyncio.AbstractEventLoop | None = None,
        writer: _Writer | None = None,
        output_transport: Callable[[OutputConfig], Transport] | None = None,
    ) -> None:
        self.config = config
        self.db_path = db_path or config.store.db
        self.simulate = simulate
        self._env = env if env is not None else os.environ
        # Every time the engine and the ages use is steady: the wall clock read once at start,
        # advanced by the monotonic clock. A wall-clock step (NTP, an operator setting the
        # time) cannot freeze a heading as "fresh" or make an age negative.
        wall0, mono0 = clock(), time.monotonic()
        self._clock: Callable[[], float] = lambda: wall0 + (time.monotonic() - mono0)
        self._wall0, self._mono0 = wall0, mono0  # _on_received computes _clock() inline
        # Under a simulated clock (``satcompass replay``, app/replay.py) the scheduler is a
        # loop-like object driven by the log's time: every timer (engine tick, output ticks,
        # status, the curve coming back from the writer) goes through ``self._loop``, so the
        # same wiring runs synchronously; the store writer then runs inline, outputs go where
        # ``output_transport`` says, and the clock is the scheduler's.
        self._scheduler = scheduler
        self._mono_clock: Callable[[], float] = time.monotonic
        if scheduler is not None:
            self._clock = self._mono_clock = scheduler.time
        self._output_transport = output_transport
        # a simulated loop may watch each output's ``due_at`` itself instead of a timer per
        # re-arm (app/replay.py's SimLoop.watch_output: the due time moves with every sample)
        self._watch_output: Callable[..., None] | None = getattr(scheduler, "watch_output", None)
        self._sim_speed = sim_speed
        self._sim_seed = sim_seed
        self.hub = Hub()
        self.store: Store = None  # type: ignore[assignment]  # set by start()
        self.session_secret = ""
        self.accounts: Accounts = None  # type: ignore[assignment]  # set by start()
        self.engine: Engine = None  # type: ignore[assignment]  # set by start()
        self.sources: list[Source] = []
        self.outputs: list[Output] = []
        self.simulator: Any = None  # app.sim.simulator.Controls in simulate mode
        self._sim_server: Any = None
        self._writer = writer if writer is not None else _Writer()
        self._tasks: list[asyncio.Task[None]] = []
        self._started = False
        self._status_dirty = True
        self._status_published = -math.inf  # loop time of the last status published
        self._status_timer: asyncio.Handle | None = None
        # per output: its timer and the loop time it is due at
        self._output_timers: dict[Output, tuple[asyncio.TimerHandle, float]] = {}
        self._tick_timer: asyncio.TimerHandle | None = None
        self._engine_errors = 0
        self._engine_last_error: str | None = None
        self._heading: HeadingOutput | None = None
        self._passing_through: list[Output] = []  # the outputs that pass GPS sentences through
        self._latency_ns: deque[int] = deque(maxlen=4096)
        self._monitor_hubs: dict[str, Hub] = {}
        self._admin_password: str | None = None
        self._settings_overrides: dict[str, Any] = {}
        self._pos_cache: tuple[float, dict[str, Any] | None, str] | None = None
        # the learned deviation: the samples of the last fit (newest first) and the curve
        self._deviation: tuple[list[DeviationSample], DeviationCurve] | None = None
        self._deviation_refit_at = math.inf
        self._loop: asyncio.AbstractEventLoop | None = None
        # surveys, verifications, bearings (set by start())
        self.fieldwork: FieldWork | None = None
        # called with every HeadingOutput after the outputs and the hub (each must be O(1))
        self.heading_listeners: list[Callable[[HeadingOutput], None]] = []
        self.mqtt: Any = None  # app.outputs.mqtt.MqttPublisher when [mqtt] is configured
        # called with every other event, after the runtime handled it (replay's report)
        self.event_listeners: list[Callable[[Event], None]] = []

    # what start() restored: the provenance of the correction in force (None: none restored)
    _restored: dict[str, Any] | None = None

    # inside _act: the store writes the engine's events call for, run in the action's
    # transaction instead of each on its own (None: each is fired on its own)
    _collecting: list[Callable[[], object]] | None = None
    _refit_after_action = False

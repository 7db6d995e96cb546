"""The field-work service: surveys, verifications and the bearing service over the heading
history, the store and the runtime's writer thread (the theory of operation is in
app/fieldwork/__init__.py).

It is built by the runtime's wiring (``Runtime.start``) against :class:`FieldWorkHost`, the few
things it needs from the runtime, so that it imports no runtime. One class (and some 800 lines), because
the survey, the verification and the bearing service share the heading history, the recording
and the store mapping; the arithmetic is in app/engine/fieldwork.py, the history in
history.py, the CSV in export.py.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Final, Protocol, TypeVar

from app.engine import HeadingOutput
from app.engine.fieldwork import (
    bearing_answer,
    circular_stats,
    entry_values,
    survey_report,
    target_azimuth,
    verification_summary,
)
from app.errors import (
    Conflict,
    Invalid,
    NotFound,
    StoreError,
    Unavailable,
    from_store,
    is_refusal,
    store_unavailable,
)
from app.fieldwork.export import (
    SURVEY_CSV_COLUMNS,
    VERIFICATION_CSV_COLUMNS,
    _csv,
    survey_csv_rows,
    verification_csv_rows,
)
from app.fieldwork.history import EntryHeading, HeadingRing, OutOfHistory
from app.isotime import iso
from app.store import Store
from app.store.rows import Survey, SurveyReading, Verification, VerificationEntry

log = logging.getLogger("satcompass.fieldwork")

T = TypeVar("T")

POLL_S: Final = 0.02  # how often the runtime's latest heading is looked at
BATCH_MAX: Final = 500  # items in one /bearing/batch request

DEFAULT_STATES: Final = ("compass only", "radar power on", "antenna rotating", "radiating")
DEFAULT_DURATION_S: Final = 60.0
MIN_DURATION_S: Final = 1.0
MAX_DURATION_S: Final = 3600.0
DEFAULT_THRESHOLD_DEG: Final = 1.0
MAX_STATES: Final = 20
MAX_NAME: Final = 80
MAX_NOTE: Final = 500

POSITION_MAX_AGE_S: Final = 10.0  # a by-position target needs a GPS fix at most this old
MIN_TARGET_DISTANCE_M: Final = 10.0  # nearer than this the azimuth means nothing
SHORT_TARGET_DISTANCE_M: Final = 2000.0  # nearer: antenna offsets of metres matter (a warning)
DEFAULT_AVERAGE_S: Final = 1.0  # a verification entry averages the heading over this long
MAX_AVERAGE_S: Final = 10.0


class FieldWorkHost(Protocol):
    """What the service needs from the runtime (``app.runtime.fieldwork_host.FieldWorkHost`` adapts it)."""

    @property
    def store(self) -> Store:
        """The store: read in a worker thread, written in :meth:`submit`'s thread."""
        ...

    @property
    def heading_listeners(self) -> list[Callable[[HeadingOutput], None]] | None:
        """Called with every heading the engine emits; None: poll :meth:`latest_heading`."""
        ...

    def now(self) -> float:
        """The runtime's clock (UNIX seconds)."""
        ...

    def latest_heading(self) -> HeadingOutput | None:
        """The last heading the engine emitted."""
        ...

    def heading(self) -> dict[str, Any]:
        """The current heading as ``GET /heading`` answers it (the compass-timeout rule)."""
        ...

    def compass_timeout_s(self) -> float:
        """The engine's compass timeout: samples further apart are not interpolated across."""
        ...

    def submit(self, fn: Callable[[], T]) -> concurrent.futures.Future[T]:
        """Run ``fn`` in the store's writer thread."""
        ...

    def own(self, task: asyncio.Task[None]) -> None:
        """Cancel and await ``task`` when the runtime stops."""
        ...


@dataclass
class Recording:
    """One state being recorded: the raw compass samples from ``started_at`` to ``ends_at``."""

    survey_id: int
    position: str
    state: str
    started_at: float
    duration_s: float
    author: str
    remote: str | None
    role: str | None
    values: list[float] = field(default_factory=list)
    last_t: float = -math.inf
    task: asyncio.Task[None] | None = None

    @property
    def ends_at(self) -> float:
        return self.started_at + self.duration_s

    def add(self, t: float, raw_deg: float) -> None:
        if t <= self.last_t or not self.started_at <= t <= self.ends_at:
            return  # a heading re-sent at the same time (after an action) is not a new sample
        self.last_t = t
        self.values.append(raw_deg)

    def as_dict(self, now: float) -> dict[str, Any]:
        mean, std, _ = circular_stats(self.values)
        return {
            "survey_id": self.survey_id,
            "position": self.position,
            "state": self.state,
            "started_at": iso(self.started_at),
            "ends_at": iso(self.ends_at),
            "duration_s": self.duration_s,
            "elapsed_s": min(self.duration_s, max(0.0, now - self.started_at)),
            "samples": len(self.values),
            "mean_deg": mean,
            "std_deg": std,
            "by": self.author,
        }


class _Refusal(Exception):
    """A StoreError the store raised on purpose (not_found, conflict, invalid), carried out of
    the writer thread as a value so that it does not count as a storage failure."""

    def __init__(self, error: StoreError) -> None:
        self.error = error


class FieldWork:
    def __init__(self, host: FieldWorkHost) -> None:
        self._host = host
        self.ring = HeadingRing()
        self._last: HeadingOutput | None = None
        self._recording: Recording | None = None
        self.last_recording_error: str | None = None
        # every heading through the runtime's per-sample listeners when it has them (exact at
        # any rate); else the latest one every POLL_S
        listeners = host.heading_listeners
        self.hooked = isinstance(listeners, list)
        if isinstance(listeners, list):
            listeners.append(self.on_heading)
        self._feeder = asyncio.get_running_loop().create_task(self._feed(), name="fieldwork-feed")
        # the runtime cancels and awaits its tasks on stop: ours end with it
        host.own(self._feeder)

    # ------------------------------------------------------------------------ heading feed

    def on_heading(self, h: HeadingOutput) -> None:
        """Take one heading event (O(1)); the same object twice is taken once."""
        if h is self._last:
            return
        self._last = h
        self.ring.add(h)  # kept as it is (no copy): a HeadingSample when it is read
        rec = self._recording
        if rec is not None and h.heading_raw_deg is not None:
            rec.add(h.t, h.heading_raw_deg)

    async def _feed(self) -> None:
        try:
            if self.hooked:
                await asyncio.Event().wait()  # nothing to poll: this task ends with the runtime
            while True:
                await asyncio.sleep(POLL_S)
                h = self._host.latest_heading()
                if h is not None and h is not self._last:
                    self.on_heading(h)
        finally:
            rec = self._recording
            if rec is not None and rec.task is not None:
                rec.task.cancel()

    def _now(self) -> float:
        return self._host.now()

    @property
    def _gap_s(self) -> float:
        return self._host.compass_timeout_s()

    # ------------------------------------------------------------------------ store access

    async def _write(self, fn: Callable[[], T]) -> T:
        def run() -> T | _Refusal:
            try:
                return fn()
            except StoreError as e:
                if is_refusal(e):
                    return _Refusal(e)
                raise

        try:
            got = await asyncio.wrap_future(self._host.submit(run))
        except StoreError as e:
            raise store_unavailable(e) from None
        if isinstance(got, _Refusal):
            raise from_store(got.error) from None
        return got

    async def _read(self, fn: Callable[[], T]) -> T:
        try:
            return await asyncio.to_thread(fn)
        except StoreError as e:
            raise from_store(e) from None

    def _action(
        self, author: str, action: str, target: int | None, value: Any, remote: str | None,
        role: str | None, reason: str | None = None,
    ) -> None:  # fmt: skip
        """Record an operator action (called in the writer thread, after the row it is about)."""
        self._host.store.record_action(
            author=author, action=action, role=role, target_id=target, value=value,
            reason=reason, remote_addr=remote, t=self._now(),
        )  # fmt: skip

    # ------------------------------------------------------------------------ bearing service

    def _sync(self) -> None:
        """Take the runtime's latest heading now rather than at the next feed period."""
        h = self._host.latest_heading()
        if h is not None and h is not self._last:
            self.on_heading(h)

    def bearing(
        self,
        relative_deg: float,
        at: float | None = None,
        *,
        field_name: str = "time",
        current: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """The true bearing of a radar bearing ``relative_deg`` (clockwise from the bow), with
        the heading sent now (``current``: the runtime's heading() already taken) or, given
        ``at`` (UNIX seconds), the heading at that time."""
        if not math.isfinite(relative_deg) or not -180.0 <= relative_deg < 360.0:
            raise Invalid("relative_deg must be in [-180, 360)", field="relative_deg")
        self._sync()
        if at is None:
            h = current if current is not None else self._host.heading()
            return bearing_answer(
                relative_deg,
                heading_deg=h.get("heading_deg"),
                heading_time=self._latest_t(),
                correction_id=h.get("correction_id"),
                correction_deg=h.get("correction_deg"),
                mode=str(h.get("mode") or "V"),
                uncertainty_deg=h.get("uncertainty_deg"),
                requested=None,
                source="latest",
            )
        try:
            got = self.ring.at(at, now=self._now(), gap_s=self._gap_s)
        except OutOfHistory as e:
            raise Invalid(str(e), field=field_name) from None
        s = got.sample
        return bearing_answer(
            relative_deg,
            heading_deg=s.heading_deg,
            heading_time=s.t if got.source in ("sample", "held") else at,
            correction_id=s.correction_id,
            correction_deg=s.correction_deg,
            mode=s.mode,
            uncertainty_deg=s.uncertainty_deg,
            requested=at,
            source=got.source,
        )

    def bearings(self, items: Sequence[tuple[float, float | None]]) -> list[dict[str, Any]]:
        """Many bearings against one picture of the heading (nothing runs in between)."""
        if len(items) > BATCH_MAX:
            raise Invalid(f"at most {BATCH_MAX} items", field="items")
        for i, (rel, _) in enumerate(items):
            if not math.isfinite(rel) or not -180.0 <= rel < 360.0:
                raise Invalid(
                    "relative_deg must be in [-180, 360)", field=f"items.{i}.relative_deg"
                )
        current = self._host.heading()
        return [
            self.bearing(rel, at, field_name=f"items.{i}.time", current=current)
            for i, (rel, at) in enumerate(items)
        ]

    def heading_over(self, at: float | None, average_s: float) -> EntryHeading:
        """The heading for a measurement made at ``at`` (None: now): the circular mean of the
        valid headings of the ``average_s`` seconds up to then that share the newest one's
        correction and mode (parked, the compass's sample noise averages out; a correction
        changing inside the window is not blended across), or for 0 the heading at that
        instant. Raises Invalid (naming ``time``) or Conflict (no valid heading then)."""
        self._sync()  # the history is up to date to the very last sample
        now = self._now()
        if at is None:
            current = self._host.heading()  # the compass-timeout rule, as /heading answers
            t_end = self.ring.newest_t
            if current.get("heading_deg") is None or current.get("mode") == "V" or t_end is None:
                raise Conflict("no valid heading now (the compass is silent or invalid)")
        else:
            try:
                single = self.ring.at(at, now=now, gap_s=self._gap_s)
            except OutOfHistory as e:
                raise Invalid(str(e), field="time") from None
            if single.source == "none":
                raise Conflict(f"no valid heading at {iso(at)}")
            t_end = at
        samples = [
            s for s in self.ring.window(t_end - average_s, t_end) if s.heading_deg is not None
        ]
        if average_s > 0 and samples:
            last = samples[-1]
            same = [
                s for s in samples if (s.correction_id, s.mode) == (last.correction_id, last.mode)
            ]
            heading, _, _ = circular_stats(
                [s.heading_deg for s in same if s.heading_deg is not None]
            )
            raws = [s.heading_raw_deg for s in same if s.heading_raw_deg is not None]
            raw, _, _ = circular_stats(raws)
            if heading is not None and raw is not None and len(raws) == len(same):
                return EntryHeading(
                    t_end, heading, raw, average_s, len(same), last.mode, last.correction_deg,
                    last.correction_id, last.uncertainty_deg,
                )  # fmt: skip
        one = self.ring.at(t_end, now=now, gap_s=self._gap_s).sample
        if one.heading_deg is None or one.heading_raw_deg is None:
            raise Conflict("no valid heading to measure with (the compass is silent or invalid)")
        return EntryHeading(
            t_end, one.heading_deg, one.heading_raw_deg, 0.0, 1, one.mode, one.correction_deg,
            one.correction_id, one.uncertainty_deg,
        )  # fmt: skip

    def _latest_t(self) -> float | None:
        h = self._host.latest_heading()
        return None if h is None else float(h.t)

    # ------------------------------------------------------------------------ surveys

    def recording(self) -> dict[str, Any] | None:
        rec = self._recording
        return None if rec is None else rec.as_dict(self._now())

    async def start_survey(
        self,
        position: str,
        *,
        states: Sequence[str] | None = None,
        duration_s: float | None = None,
        threshold_deg: float | None = None,
        note: str | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        position = _name(position, "position")
        names = [_name(s, "states") for s in (states if states is not None else DEFAULT_STATES)]
        if not 2 <= len(names) <= MAX_STATES:
            raise Invalid(f"states: give 2 to {MAX_STATES} states", field="states")
        if len({n.casefold() for n in names}) != len(names):
            raise Invalid("states: each state once", field="states")
        duration = DEFAULT_DURATION_S if duration_s is None else duration_s
        if not math.isfinite(duration) or not MIN_DURATION_S <= duration <= MAX_DURATION_S:
            raise Invalid(
                f"duration_s must be in [{MIN_DURATION_S:g}, {MAX_DURATION_S:g}]",
                field="duration_s",
            )
        threshold = DEFAULT_THRESHOLD_DEG if threshold_deg is None else threshold_deg
        if not math.isfinite(threshold) or not 0.0 < threshold <= 45.0:
            raise Invalid("threshold_deg must be in (0, 45]", field="threshold_deg")
        note = _note(note)
        store = self._host.store

        def write() -> Survey:
            s = store.add_survey(
                position=position, states=names, duration_s=duration, threshold_deg=threshold,
                note=note, by=author,
            )  # fmt: skip
            self._action(author, "survey.start", s.id, {"position": position, "states": names,
                         "duration_s": duration, "threshold_deg": threshold}, remote, role)  # fmt: skip
            return s

        survey = await self._write(write)
        return self._survey_dict(survey, [])

    async def record(
        self,
        survey_id: int,
        state: str,
        *,
        duration_s: float | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        """Start recording ``state`` now for the survey's duration (or ``duration_s``). Returns
        at once; the reading is stored when the time is up."""
        survey = await self._get_survey(survey_id)
        if survey.status != "open":
            raise Conflict(f"survey {survey_id} is finished")
        if state not in survey.states:
            raise Invalid(
                f"state {state!r} is not one of this survey's states: {', '.join(survey.states)}",
                field="state",
            )
        duration = survey.duration_s if duration_s is None else duration_s
        if not math.isfinite(duration) or not MIN_DURATION_S <= duration <= MAX_DURATION_S:
            raise Invalid(
                f"duration_s must be in [{MIN_DURATION_S:g}, {MAX_DURATION_S:g}]",
                field="duration_s",
            )
        busy = self._recording
        if busy is not None:
            raise Conflict(
                f"“{busy.state}” of survey {busy.survey_id} ({busy.position}) is being recorded "
                "until " + str(iso(busy.ends_at))
            )
        rec = Recording(
            survey_id, survey.position, state, self._now(), duration, author, remote, role
        )
        self._recording = rec
        self.last_recording_error = None
        rec.task = asyncio.get_running_loop().create_task(
            self._finish_recording(rec), name=f"survey-{survey_id}-record"
        )
        return await self.survey(survey_id)

    async def _finish_recording(self, rec: Recording) -> None:
        try:
            # the end of the window, plus two feed periods for its last samples to come in
            await asyncio.sleep(max(0.0, rec.ends_at - self._now()) + 2 * POLL_S)
            mean, std, max_dev = circular_stats(rec.values)
            store = self._host.store

            def write() -> SurveyReading:
                r = store.add_survey_reading(
                    rec.survey_id, state=rec.state, started_at=rec.started_at,
                    ended_at=rec.ends_at, samples=len(rec.values), mean_deg=mean, std_deg=std,
                    max_dev_deg=max_dev, by=rec.author,
                )  # fmt: skip
                self._action(rec.author, "survey.record", rec.survey_id,
                             {"state": rec.state, "samples": len(rec.values), "mean_deg": mean,
                              "std_deg": std}, rec.remote, rec.role)  # fmt: skip
                return r

            try:
                await self._write(write)
            except (Unavailable, Conflict, NotFound, Invalid) as e:
                self.last_recording_error = (
                    f"“{rec.state}” of survey {rec.survey_id} was not saved: {e.message}"
                )
                log.error("survey %d: %s", rec.survey_id, self.last_recording_error)
        finally:
            if self._recording is rec:
                self._recording = None

    async def finish_survey(
        self, survey_id: int, *, author: str, remote: str | None = None, role: str | None = None
    ) -> dict[str, Any]:
        rec = self._recording
        if rec is not None and rec.survey_id == survey_id:
            raise Conflict(f"“{rec.state}” is still being recorded")
        store = self._host.store

        def write() -> Survey:
            s = store.finish_survey(survey_id, by=author)
            self._action(author, "survey.finish", survey_id, None, remote, role)
            return s

        await self._write(write)
        return await self.survey(survey_id)

    async def _get_survey(self, survey_id: int) -> Survey:
        s = await self._read(lambda: self._host.store.get_survey(survey_id))
        if s is None:
            raise NotFound(f"no survey {survey_id}")
        return s

    async def survey(self, survey_id: int) -> dict[str, Any]:
        store = self._host.store

        def read() -> tuple[Survey | None, list[SurveyReading]]:
            s = store.get_survey(survey_id)
            return s, (store.list_survey_readings(survey_id) if s is not None else [])

        s, readings = await self._read(read)
        if s is None:
            raise NotFound(f"no survey {survey_id}")
        return self._survey_dict(s, readings)

    async def surveys(self, *, limit: int = 50, offset: int = 0) -> dict[str, Any]:
        store = self._host.store

        def read() -> tuple[list[tuple[Survey, list[SurveyReading]]], int]:
            items = store.list_surveys(limit=limit, offset=offset)
            return [(s, store.list_survey_readings(s.id)) for s in items], store.count_surveys()

        items, total = await self._read(read)
        return {"items": [self._survey_dict(s, r) for s, r in items], "total": total}

    def _survey_dict(self, s: Survey, readings: Sequence[SurveyReading]) -> dict[str, Any]:
        rec = self._recording
        d = asdict(s)
        d["created_at_iso"] = iso(s.created_at)
        d["finished_at_iso"] = iso(s.finished_at)
        d["report"] = survey_report(s, readings)
        d["readings"] = [
            asdict(r)
            | {
                "started_at_iso": iso(r.started_at),
                "ended_at_iso": iso(r.ended_at),
                "created_at_iso": iso(r.created_at),
            }
            for r in readings
        ]
        d["recording"] = (
            rec.as_dict(self._now()) if rec is not None and rec.survey_id == s.id else None
        )
        d["last_recording_error"] = self.last_recording_error
        return d

    async def survey_csv(self, survey_id: int | None = None) -> str:
        """One row per state (its newest reading) of one survey, or of every survey."""
        if survey_id is not None:
            surveys = [await self.survey(survey_id)]
        else:
            surveys, offset = [], 0
            while True:
                got = await self.surveys(limit=1000, offset=offset)
                surveys += got["items"]
                offset += 1000
                if offset >= got["total"]:
                    break
        return _csv(SURVEY_CSV_COLUMNS, survey_csv_rows(surveys))

    # ------------------------------------------------------------------------ verifications

    async def start_verification(
        self,
        target: str,
        *,
        azimuth_deg: float | None = None,
        lat: float | None = None,
        lon: float | None = None,
        note: str | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        target = _name(target, "target")
        if azimuth_deg is not None:
            if lat is not None or lon is not None:
                raise Invalid("give the target's azimuth_deg or its lat/lon, not both",
                              field="azimuth_deg")  # fmt: skip
            if not math.isfinite(azimuth_deg) or not 0.0 <= azimuth_deg < 360.0:
                raise Invalid("azimuth_deg must be in [0, 360)", field="azimuth_deg")
        else:
            if lat is None or lon is None:
                raise Invalid(
                    "give the target's known true azimuth (azimuth_deg) or its position "
                    "(lat and lon)",
                    field="lat" if lon is not None else "lon" if lat is not None else "azimuth_deg",
                )
            if not math.isfinite(lat) or not -90.0 <= lat <= 90.0:
                raise Invalid("lat must be in [-90, 90]", field="lat")
            if not math.isfinite(lon) or not -180.0 <= lon <= 180.0:
                raise Invalid("lon must be in [-180, 180]", field="lon")
        note = _note(note)
        store = self._host.store

        def write() -> Verification:
            v = store.add_verification(
                target=target, azimuth_deg=azimuth_deg, target_lat=lat, target_lon=lon,
                note=note, by=author,
            )  # fmt: skip
            self._action(author, "verification.start", v.id,
                         {"target": target, "azimuth_deg": azimuth_deg, "lat": lat, "lon": lon},
                         remote, role)  # fmt: skip
            return v

        v = await self._write(write)
        return self._verification_dict(v, [])

    async def add_entry(
        self,
        verification_id: int,
        relative_deg: float,
        *,
        at: float | None = None,
        average_s: float = DEFAULT_AVERAGE_S,
        note: str | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        """Measure the target now (or at ``at``, from the heading history): the radar's
        relative bearing ``relative_deg`` with the heading then, averaged over the
        ``average_s`` seconds before (see :meth:`heading_over`)."""
        if not math.isfinite(relative_deg) or not -180.0 <= relative_deg < 360.0:
            raise Invalid("relative_deg must be in [-180, 360)", field="relative_deg")
        if not math.isfinite(average_s) or not 0.0 <= average_s <= MAX_AVERAGE_S:
            raise Invalid(f"average_s must be in [0, {MAX_AVERAGE_S:g}]", field="average_s")
        note = _note(note)
        v = await self._get_verification(verification_id)
        if v.status != "open":
            raise Conflict(f"verification {verification_id} is finished")
        got = self.heading_over(at, average_s)
        heading, raw, t = got.heading_deg, got.heading_raw_deg, got.t
        mode, corr, cid, unc = got.mode, got.correction_deg, got.correction_id, got.uncertainty_deg
        lat = lon = distance = None
        if v.azimuth_deg is not None:
            known = v.azimuth_deg
        else:
            assert v.target_lat is not None and v.target_lon is not None
            pos = self._host.heading().get("position")
            if (
                not isinstance(pos, dict)
                or pos.get("lat") is None
                or (pos.get("age_s") is not None and pos["age_s"] > POSITION_MAX_AGE_S)
            ):
                raise Conflict(
                    "no current GPS position to compute the target's azimuth from "
                    f"(needs a fix at most {POSITION_MAX_AGE_S:g} s old)"
                )
            lat, lon = float(pos["lat"]), float(pos["lon"])
            known, distance = target_azimuth(lat, lon, v.target_lat, v.target_lon)
            if distance < MIN_TARGET_DISTANCE_M:
                raise Conflict(
                    f"the target is {distance:.0f} m away: too close for its azimuth to mean "
                    "anything"
                )
        vals = entry_values(float(heading), float(raw), relative_deg, known)
        store = self._host.store

        def write() -> VerificationEntry:
            e = store.add_verification_entry(
                verification_id, t=float(t), relative_deg=relative_deg, heading_deg=float(heading),
                heading_raw_deg=float(raw), average_s=got.average_s, samples=got.samples,
                correction_deg=corr, correction_id=cid,
                mode=str(mode), uncertainty_deg=unc, true_deg=vals["true_deg"],
                known_az_deg=known, error_deg=vals["error_deg"],
                compass_error_deg=vals["compass_error_deg"], lat=lat, lon=lon,
                distance_m=distance, note=note, by=author,
            )  # fmt: skip
            self._action(author, "verification.entry", verification_id,
                         {"entry": e.id, "relative_deg": relative_deg,
                          "error_deg": vals["error_deg"]}, remote, role)  # fmt: skip
            return e

        await self._write(write)
        return await self.verification(verification_id)

    async def exclude_entry(
        self,
        verification_id: int,
        entry_id: int,
        excluded: bool,
        *,
        reason: str | None = None,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        reason = _note(reason, "reason")
        if excluded and not reason:
            raise Invalid("give a reason for leaving the entry out", field="reason")
        store = self._host.store

        def write() -> VerificationEntry:
            entries = store.list_verification_entries(verification_id)
            if not any(e.id == entry_id for e in entries):
                raise StoreError(
                    f"verification {verification_id} has no entry {entry_id}", "not_found"
                )
            e = store.set_verification_entry_excluded(entry_id, excluded, by=author, reason=reason)
            self._action(author, "verification.exclude", verification_id,
                         {"entry": entry_id, "excluded": excluded}, remote, role, reason)  # fmt: skip
            return e

        await self._write(write)
        return await self.verification(verification_id)

    async def finish_verification(
        self,
        verification_id: int,
        *,
        author: str,
        remote: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        store = self._host.store

        def write() -> Verification:
            v = store.finish_verification(verification_id, by=author)
            self._action(author, "verification.finish", verification_id, None, remote, role)
            return v

        await self._write(write)
        return await self.verification(verification_id)

    async def _get_verification(self, verification_id: int) -> Verification:
        v = await self._read(lambda: self._host.store.get_verification(verification_id))
        if v is None:
            raise NotFound(f"no verification {verification_id}")
        return v

    async def verification(self, verification_id: int) -> dict[str, Any]:
        store = self._host.store

        def read() -> tuple[Verification | None, list[VerificationEntry]]:
            v = store.get_verification(verification_id)
            return v, (store.list_verification_entries(verification_id) if v is not None else [])

        v, entries = await self._read(read)
        if v is None:
            raise NotFound(f"no verification {verification_id}")
        return self._verification_dict(v, entries)

    async def verifications(self, *, limit: int = 50, offset: int = 0) -> dict[str, Any]:
        store = self._host.store

        def read() -> tuple[list[tuple[Verification, list[VerificationEntry]]], int]:
            items = store.list_verifications(limit=limit, offset=offset)
            return (
                [(v, store.list_verification_entries(v.id)) for v in items],
                store.count_verifications(),
            )

        items, total = await self._read(read)
        return {"items": [self._verification_dict(v, e) for v, e in items], "total": total}

    def _verification_dict(
        self, v: Verification, entries: Sequence[VerificationEntry]
    ) -> dict[str, Any]:
        d = asdict(v)
        d["by_position"] = v.azimuth_deg is None
        d["created_at_iso"] = iso(v.created_at)
        d["finished_at_iso"] = iso(v.finished_at)
        d["entries"] = [
            asdict(e)
            | {
                "t_iso": iso(e.t),
                "created_at_iso": iso(e.created_at),
                "short_range": e.distance_m is not None and e.distance_m < SHORT_TARGET_DISTANCE_M,
            }
            for e in entries
        ]
        d["summary"] = verification_summary(entries)
        return d

    async def verification_csv(self, verification_id: int) -> str:
        v = await self.verification(verification_id)
        return _csv(VERIFICATION_CSV_COLUMNS, verification_csv_rows(v))


def _name(value: Any, field_name: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise Invalid(f"{field_name}: a name is needed", field=field_name)
    text = " ".join(value.split())
    if len(text) > MAX_NAME:
        raise Invalid(f"{field_name}: at most {MAX_NAME} characters", field=field_name)
    return text


def _note(value: str | None, field_name: str = "note") -> str | None:
    if value is None:
        return None
    text = value.strip()
    if len(text) > MAX_NOTE:
        raise Invalid(f"{field_name}: at most {MAX_NOTE} characters", field=field_name)
    return text or None

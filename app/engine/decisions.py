"""The decision table: what the engine does with each new correction, as rows it walks.

Theory of operation
===================

The engine's decisions are data, in the manner of h11's state tables: each is a row of
*condition on what is known → action → the words the operator reads*, and the engine walks
the rows top to bottom; the first row whose condition holds is carried out. Nothing else
decides. There are two tables, each with one job:

- :data:`app.engine.evidence.RULES` — *which sensor moved*. Walked on an ACU sample out of line
  with the site's baseline and on every new correction against the one in use (the compass,
  the pointing, the signal, the position): ``none`` / ``weak`` / ``new_deployment`` /
  ``reject`` / ``recorrect``.
- :data:`DECISIONS` (here) — *what a new correction does*. Walked once per correction (three
  agreeing results within their protection level), on a :class:`Situation`: the new value,
  the kind of correction in use and the gap to it, the approval mode, the results' spread,
  and the answer of the evidence table (whether the change is the antenna's, not the
  compass's). Each row names:

    action    confirm  the correction in use is verified again (CorrectionConfirmed)
              apply    the new one is put in use (CorrectionApplied, author ``engine``)
              propose  it waits for an operator (CorrectionProposed)
              reject   the change is the antenna's: never applied; alarm ``pointing_jump``,
                       verification waits for a fresh acquisition (app/engine/evidence.py)
    reason    the words on the CorrectionApplied / CorrectionProposed (the console and the
              audit trail show them)
    alarm     raised first, with ``detail`` (``{value}``, ``{applied}`` and the settings);
              ``count`` is the gate counter bumped with it
    withdraw  a pending proposal is withdrawn first, with these words
    stale     the correction in use is marked stale (key of STALE_REASONS) before proposing

  The side effects come in that order: count, alarm, withdraw, stale, action.

The step the console shows (:data:`app.engine.config.STEPS`: moving, settling, awaiting
approval, waiting, monitoring, measuring; first match wins) is an ordered list too, but it is
derived by ``Engine._derive_step`` as code in the list's order, not walked as rows: it runs on
every state update, and a walked table measured 1.1 µs a call against 0.2 µs (about 3 % of
the engine's throughput on bench/replay.py's log). Tests pin the order of both.

Order matters where conditions overlap: a refinement (auto approval, the new value more
than ``refine_threshold_deg`` from the applied one) is a confirmation too, and a refinement
the evidence blames on the antenna must not be applied; a correction too large is never
applied even where nothing is in use; a change of the antenna's is rejected before any
disturbance is considered. tests/test_engine_decisions.py has a test per row (a situation
only that row and the rows after it match) and one that fails when the rows are reordered.

Pure: no state, no I/O, no clock. The engine (app/engine/life.py) builds the situation and
carries out the row.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Literal

from app.engine.config import EngineConfig

# the correction in use, by kind: none; an override (any deployment); one of another
# deployment; an estimate from the deviation curve (counts as nothing measured here); a
# measured (satellite) or restored one of this deployment
Applied = Literal["none", "override", "elsewhere", "estimated", "satellite", "restored"]
Action = Literal["confirm", "apply", "propose", "reject"]


@dataclass(frozen=True, slots=True)
class Situation:
    """What the decision on a new correction looks at."""

    value_deg: float  # the new correction c
    applied: Applied
    gap_deg: float  # |c − the correction in use| (wrapped; inf when none)
    spread_deg: float  # the spread of c's results
    auto: bool  # auto approval
    # the evidence rules (app/engine/evidence.py) say the change from the correction in use
    # is not the compass's alone: the antenna pointing moved
    pointing_moved: bool = False


@dataclass(frozen=True, slots=True)
class Decision:
    key: str
    when: str  # the condition, in words (docs/engine.md)
    test: Callable[[Situation, EngineConfig], bool]
    action: Action
    does: str  # what happens, in words (docs/engine.md)
    reason: str | None = None
    alarm: str | None = None
    detail: str = ""
    count: str | None = None
    withdraw: str | None = None
    stale: str | None = None


def _here(s: Situation) -> bool:
    """A measured or restored correction of this deployment is in use."""
    return s.applied == "satellite" or s.applied == "restored"


def _follows(s: Situation, c: EngineConfig) -> bool:
    """The new correction agrees with the one in use here (within follow_threshold_deg)."""
    return _here(s) and s.gap_deg <= c.follow_threshold_deg


def _refines(s: Situation, c: EngineConfig) -> bool:
    """It agrees, and with auto approval is worth taking: more than refine_threshold_deg off,
    from results that agree this closely among themselves (three results spread over a run of
    small compass steps would blend them)."""
    return (
        _follows(s, c)
        and s.auto
        and s.gap_deg > c.refine_threshold_deg
        and s.spread_deg <= c.refine_threshold_deg
    )


def _nothing_here(s: Situation) -> bool:
    return s.applied == "none" or s.applied == "estimated" or s.applied == "elsewhere"


_CONFIRMED: Final = "the applied correction was confirmed"
_SUPERSEDED: Final = "superseded by an applied correction"

DECISIONS: Final[tuple[Decision, ...]] = (
    Decision(
        "refine_repointed",
        "it would refine the correction in use, but the evidence says the antenna pointing moved",
        lambda s, c: _refines(s, c) and s.pointing_moved,
        "reject",
        "not applied: alarm pointing_jump; verification waits for a fresh acquisition",
        withdraw=_CONFIRMED,
    ),
    Decision(
        "refine",
        "auto approval; |c − applied| ≤ follow_threshold_deg but > refine_threshold_deg; c's "
        "results within refine_threshold_deg",
        _refines,
        "apply",
        "c replaces the correction in use (refined, no alarm): mode A",
        reason="refined",
        withdraw=_CONFIRMED,
    ),
    Decision(
        "confirm",
        "|c − applied| ≤ follow_threshold_deg, same deployment, not an override or an estimate",
        _follows,
        "confirm",
        "the correction in use is verified again: mode A",
        withdraw=_CONFIRMED,
    ),
    Decision(
        "too_large",
        "|c| > max_correction_deg",
        lambda s, c: abs(s.value_deg) > c.max_correction_deg,
        "propose",
        "propose (never applied automatically); alarm correction_too_large",
        reason="correction_too_large",
        alarm="correction_too_large",
        detail="measured {value:+.2f}°, limit ±{max_correction_deg:g}°",
        count="correction_too_large",
    ),
    Decision(
        "override",
        "an override is in force",
        lambda s, c: s.applied == "override",
        "propose",
        "propose (the operator decides)",
        reason="override in force",
    ),
    Decision(
        "fresh",
        "auto approval; nothing measured in this deployment (an estimate from the deviation "
        "curve counts as nothing)",
        lambda s, c: _nothing_here(s) and s.auto,
        "apply",
        "apply: mode A",
        withdraw=_SUPERSEDED,
    ),
    Decision(
        "fresh_manual",
        "manual approval; nothing measured in this deployment",
        lambda s, c: _nothing_here(s),
        "propose",
        "propose",
        reason="manual approval",
    ),
    Decision(
        "repointed",
        "c disagrees with the correction in use and the evidence says the antenna pointing moved",
        lambda s, c: _here(s) and s.pointing_moved,
        "reject",
        "not applied: alarm pointing_jump; verification waits for a fresh acquisition",
    ),
    Decision(
        "restored",
        "auto approval; c disagrees with a correction restored after a restart",
        lambda s, c: s.applied == "restored" and s.auto,
        "apply",
        "apply, without the disturbed alarm (the vehicle may have moved while down)",
        reason="restored not confirmed",
        withdraw=_SUPERSEDED,
    ),
    Decision(
        "restored_manual",
        "manual approval; c disagrees with a restored correction",
        lambda s, c: s.applied == "restored",
        "propose",
        "the restored one goes stale (disagrees); propose",
        reason="restored not confirmed",
        stale="disagrees",
    ),
    Decision(
        "disturbed",
        "auto approval; c disagrees with the measured correction in use (the compass moved)",
        lambda s, c: s.applied == "satellite" and s.auto,
        "apply",
        "alarm compass_disturbed; apply",
        reason="compass_disturbed",
        alarm="compass_disturbed",
        detail="{value:+.2f}° measured and applied automatically (was {applied:+.2f}°)",
        withdraw=_SUPERSEDED,
    ),
    Decision(
        "disturbed_manual",
        "manual approval; c disagrees with the measured correction in use",
        lambda s, c: s.applied == "satellite",
        "propose",
        "alarm compass_disturbed; the correction in use goes stale (disagrees); propose",
        reason="compass_disturbed",
        alarm="compass_disturbed",
        detail="{value:+.2f}° measured, {applied:+.2f}° in use (not verified): the proposal "
        "waits for an operator",
        stale="disagrees",
    ),
)
DECISIONS_BY_KEY: Final = {d.key: d for d in DECISIONS}


def decide(situation: Situation, config: EngineConfig) -> Decision:
    """The first row of :data:`DECISIONS` whose condition holds. Every situation has one (the
    rows cover every kind of correction in use, either approval and either side of each
    threshold; a test walks them all): LookupError would be a defect of the table."""
    for row in DECISIONS:
        if row.test(situation, config):
            return row
    raise LookupError(f"no decision row for {situation!r}")


__all__ = ["DECISIONS", "DECISIONS_BY_KEY", "Action", "Applied", "Decision", "Situation", "decide"]

"""The engine's parts own their state (docs/engine.md "Layout"): checked on the source.

Each part (a mixin class of :class:`Engine`, one module each) declares the attributes it owns
at the top of its class. These tests read the modules' syntax trees: no attribute is owned
twice, the engine sets nothing that no part owns, what a part declares it uses of the others
(its ``TYPE_CHECKING`` block) it uses and they have, and a part assigns another part's
attribute only where :data:`HANDOFFS` says so. A new cross-part write fails until it is
listed here (or moved into the part that owns the state); a listed one that went away fails
too, so the list stays the true map of the coupling. (Writes through a local name, such as
``a.stale = ...`` on the correction in use, are not seen by this check.)
"""

from __future__ import annotations

import ast
from pathlib import Path

from app.engine import Engine

ENGINE = Path(__file__).resolve().parent.parent / "app" / "engine"
PARTS = {
    "compass": "CompassPart",
    "motion": "MotionPart",
    "window": "WindowPart",
    "results": "ResultsPart",
    "life": "LifePart",
    "alarms": "AlarmsPart",
}

# (module, method, attribute of another part it assigns): the known hand-offs
HANDOFFS = {
    # the face: settings, timeouts, operator actions and the derived state
    ("core", "_settings_changed", "_elev_cache"),
    ("core", "_update", "_gate"),
    ("core", "_update", "_last_gate"),
    ("core", "operator", "_applied"),
    ("core", "operator", "_decided"),
    ("core", "operator", "_estimate_due"),
    ("core", "operator", "_proposal"),
    ("core", "set_config", "_variation"),
    ("core", "set_config", "_wmm_date"),
    ("core", "tick", "_compass_lost"),
    ("core", "tick", "_gate"),
    ("core", "tick", "_heading_raw"),
    # a new correction ends a loss of evidence (the evidence model's state)
    ("life", "_apply", "_ev"),
    ("life", "_confirm", "_ev"),
    # a rejected re-pointing drops the result step test's suspect
    ("life", "_reject_repointing", "_step_suspect"),
    # motion: an estimate is due at the next stop; the moving gate shows
    ("motion", "_motion", "_estimate_due"),
    ("motion", "_motion", "_gate"),
    # a result is counted with the sentences; a wide protection level shows its value
    ("results", "_take_result", "_counts"),
    ("results", "_take_result", "_gate_values"),
    # the window's compass statistics are emptied with it; its noise is the compass's
    ("window", "_restart_window", "_carc"),
    ("window", "_window_full", "_compass_noise_deg"),
}


def _class(module: str, name: str) -> ast.ClassDef:
    tree = ast.parse((ENGINE / f"{module}.py").read_text())
    return next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == name)


def _declared(cls: ast.ClassDef) -> set[str]:
    return {
        n.target.id
        for n in cls.body
        if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)
    }


def _self_writes(fn: ast.FunctionDef) -> set[str]:
    """Attributes of ``self`` that ``fn`` assigns (``self.x = ``, ``self.x += ``,
    ``self.x.y = ``, ``self.x[k] = ``)."""
    out: set[str] = set()
    for node in ast.walk(fn):
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AugAssign | ast.AnnAssign):
            targets = [node.target]
        else:
            continue
        for target in targets:
            for t in ast.walk(target):
                if (
                    isinstance(t, ast.Attribute)
                    and isinstance(t.value, ast.Name)
                    and t.value.id == "self"
                ):
                    out.add(t.attr)
    return out


def _owned() -> dict[str, tuple[ast.ClassDef, set[str]]]:
    owned = {mod: (_class(mod, cls), _declared(_class(mod, cls))) for mod, cls in PARTS.items()}
    face = _class("core", "Engine")
    init = next(n for n in face.body if isinstance(n, ast.FunctionDef) and n.name == "__init__")
    owned["core"] = (face, _self_writes(init))
    return owned


def test_no_attribute_is_owned_by_two_parts() -> None:
    owned = _owned()
    seen: dict[str, str] = {}
    for mod, (_, attrs) in owned.items():
        for a in attrs:
            assert a not in seen, f"{a} is owned by {seen[a]} and {mod}"
            seen[a] = mod


def test_every_attribute_of_a_new_engine_is_owned_by_one_part() -> None:
    owned = set().union(*(attrs for _, attrs in _owned().values()))
    state = set(vars(Engine()))
    assert state - owned == set()  # set but owned by no part
    assert owned - state == set()  # declared but never set


def test_a_part_assigns_another_part_s_state_only_where_listed() -> None:
    found = set()
    for mod, (cls, own) in _owned().items():
        for fn in cls.body:
            if isinstance(fn, ast.FunctionDef):
                found |= {(mod, fn.name, a) for a in _self_writes(fn) - own}
    assert found - HANDOFFS == set(), "a new cross-part write: move it or list it"
    assert HANDOFFS - found == set(), "a listed hand-off is gone: drop it from the list"


def _declared_uses(cls: ast.ClassDef) -> set[str]:
    """Names in the class's ``if TYPE_CHECKING:`` block: what it says it uses of the others."""
    out: set[str] = set()
    for node in cls.body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name):
            assert node.test.id == "TYPE_CHECKING"
            for n in node.body:
                if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name):
                    out.add(n.target.id)
                elif isinstance(n, ast.FunctionDef):
                    out.add(n.name)
    return out


def test_what_a_part_declares_it_uses_of_the_others_it_uses_and_they_have() -> None:
    owned = _owned()
    methods = {
        mod: {n.name for n in cls.body if isinstance(n, ast.FunctionDef)}
        for mod, (cls, _) in owned.items()
    }
    for mod in PARTS:
        cls = owned[mod][0]
        uses = {
            n.attr
            for fn in cls.body
            if isinstance(fn, ast.FunctionDef)
            for n in ast.walk(fn)
            if isinstance(n, ast.Attribute)
            and isinstance(n.value, ast.Name)
            and n.value.id == "self"
        }
        for name in _declared_uses(cls):
            assert name in uses, f"{mod} declares {name} but does not use it"
            others = [m for m in owned if m != mod and (name in owned[m][1] or name in methods[m])]
            assert others, f"{mod} declares {name}, which no other part has"

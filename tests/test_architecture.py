"""The house rules (docs/architecture.md), asserted from the import graph of app/.

The graph is read from the source, not from a running interpreter: every ``app/**/*.py`` is
parsed and every import in it counts, at the top of the module, inside a function (a lazy
import) or under ``if TYPE_CHECKING:`` alike, because each one is a dependency someone has to
know about, and a lazy import is how a cycle is usually held open. A node is a module
(``app.store.store``; a package is its ``__init__``); ``from app.web import views`` is an edge
to the module ``app.web.views``, ``from app.store import Store`` one to the package
``app.store``. Importing ``a.b.c`` is an edge to ``a.b.c`` only: that Python runs ``a.b``'s
``__init__`` first is not counted, or every package would be a cycle with its own modules.

The rules:

* the core (geodesy, satellites, isotime, the error tree, nmea, engine) imports nothing else of
  app/ (not the shell, the faces or the store), and nothing that does I/O or reads a clock;
* the faces (api, web, fleet) import neither the store nor each other;
* there are no import cycles.

A violation that must stay for a while is listed in one of the two ALLOWLISTs below, with the
change that will remove it (both are empty now). An entry whose violation has gone fails the test too, so the list only shrinks: delete the
entry in the commit that removes the violation.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from tests.conftest import ROOT

# ------------------------------------------------------------------------------------------------
# The parts of the house (module-name prefixes: "app.engine" is app.engine and app.engine.*)

CORE = (
    "app.geodesy",
    "app.satellites",
    "app.isotime",
    "app.errors",  # the one error tree (#17 item 1): plain classes, importable from anywhere
    "app.nmea",
    "app.engine",  # field work's pure maths joins here (#17 item 6); add its module if elsewhere
)
# The faces: the JSON API and the console (app/faces holds what both share and is neither). The
# fleet view's routes are app/api/fleet.py and app/web/fleet.py; app/fleet itself is shell (its
# subscriber and state) with service.py as the fleet app's composition root, as app/server.py
# is the vehicle's: composition roots may import faces and the store.
FACES = ("app.api", "app.web")
STORE = ("app.store",)

# What the core may not import from outside app/ either: I/O, the event loop, the clock, the web.
NOT_IN_THE_CORE = frozenset(
    {
        "asyncio",
        "io",
        "os",
        "pathlib",
        "selectors",
        "shutil",
        "signal",
        "socket",
        "sqlite3",
        "subprocess",
        "threading",
        "multiprocessing",
        "time",  # the core reads no clock: time is passed in
        "fastapi",
        "starlette",
        "uvicorn",
        "httpx",
        "jinja2",
        "serial",
        "serial_asyncio_fast",
        "aiomqtt",
        "paho",
    }
)

# ------------------------------------------------------------------------------------------------
# ALLOWLISTS: today's violations (importer, imported) -> why it is still here. Each entry must
# still be a violation; remove it with the change that removes the import.

LAYER_ALLOWLIST: dict[tuple[str, str], str] = {}  # empty since #17 (auth, store, faces split)

CYCLE_ALLOWLIST: dict[tuple[str, str], str] = {}  # empty since #17 (errors, field work, kinds)

# ------------------------------------------------------------------------------------------------
# The graph


@dataclass
class Graph:
    modules: dict[str, Path]
    edges: dict[str, set[str]] = field(default_factory=dict)  # within the package
    where: dict[tuple[str, str], list[str]] = field(default_factory=dict)  # "file:line"
    external: dict[str, dict[str, list[str]]] = field(default_factory=dict)  # top-level names

    def at(self, edge: tuple[str, str]) -> str:
        return ", ".join(self.where.get(edge, ["?"]))


def module_names(root: Path, package: str) -> dict[str, Path]:
    names: dict[str, Path] = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        names[".".join(parts)] = path
    return names


def build_graph(root: Path, package: str = "app") -> Graph:
    """Every import of every module of ``package`` (a folder of ``root``), wherever it stands."""
    g = Graph(module_names(root, package))
    for name, path in g.modules.items():
        g.edges[name] = set()
        g.external[name] = {}
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        rel = path.relative_to(root)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")[: len(here.split(".")) - node.level + 1]
                    mod = ".".join([*base, *([node.module] if node.module else [])])
                else:
                    mod = node.module or ""
                targets = [
                    f"{mod}.{a.name}" if f"{mod}.{a.name}" in g.modules else mod for a in node.names
                ]
            for target in targets:
                top = target.split(".")[0]
                at = f"{rel}:{node.lineno}"
                if top != package:
                    seen = g.external[name].setdefault(top, [])
                    if at not in seen:
                        seen.append(at)
                    continue
                while target and target not in g.modules:  # an attribute of a module
                    target = target.rpartition(".")[0]
                if target and target != name:
                    g.edges[name].add(target)
                    seen = g.where.setdefault((name, target), [])
                    if at not in seen:
                        seen.append(at)
    return g


def part_of(module: str, prefixes: Iterable[str]) -> str | None:
    for p in prefixes:
        if module == p or module.startswith(p + "."):
            return p
    return None


def layer_violations(g: Graph) -> dict[tuple[str, str], str]:
    """(importer, imported) -> the rule it breaks."""
    out: dict[tuple[str, str], str] = {}
    for a, targets in g.edges.items():
        for b in targets:
            if part_of(a, CORE) and not part_of(b, CORE):
                out[a, b] = "the core imports only the core"
            face_a, face_b = part_of(a, FACES), part_of(b, FACES)
            if face_a and part_of(b, STORE):
                out[a, b] = "a face does not import the store"
            elif face_a and face_b and face_a != face_b:
                out[a, b] = "a face does not import another face"
    return out


def cycles(edges: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return sorted(found)


def without(
    edges: Mapping[str, set[str]], removed: Iterable[tuple[str, str]]
) -> dict[str, set[str]]:
    out = {a: set(bs) for a, bs in edges.items()}
    for a, b in removed:
        out.get(a, set()).discard(b)
    return out


GRAPH = build_graph(ROOT)


# ------------------------------------------------------------------------------------------------
# The rules


def test_the_core_imports_nothing_from_the_shell_the_faces_or_the_store() -> None:
    bad = {
        e: rule
        for e, rule in layer_violations(GRAPH).items()
        if part_of(e[0], CORE) and e not in LAYER_ALLOWLIST
    }
    assert not bad, "\n".join(f"{a} imports {b} ({GRAPH.at((a, b))})" for a, b in sorted(bad))


def test_the_core_does_no_io_and_reads_no_clock() -> None:
    bad = [
        f"{m} imports {name} ({', '.join(at)})"
        for m, names in sorted(GRAPH.external.items())
        if part_of(m, CORE)
        for name, at in sorted(names.items())
        if name in NOT_IN_THE_CORE
    ]
    assert not bad, "\n".join(bad)


def test_the_faces_import_neither_the_store_nor_each_other() -> None:
    bad = {
        e: rule
        for e, rule in layer_violations(GRAPH).items()
        if part_of(e[0], FACES) and e not in LAYER_ALLOWLIST
    }
    assert not bad, "\n".join(
        f"{a} imports {b}: {rule} ({GRAPH.at((a, b))})" for (a, b), rule in sorted(bad.items())
    )


def test_there_are_no_import_cycles() -> None:
    found = cycles(without(GRAPH.edges, CYCLE_ALLOWLIST))
    assert not found, "\n".join(
        " <-> ".join(c)
        + ": "
        + "; ".join(
            f"{a} -> {b} ({GRAPH.at((a, b))})" for a in c for b in sorted(GRAPH.edges[a]) if b in c
        )
        for c in found
    )


def test_every_allowlisted_violation_still_exists_so_the_lists_only_shrink() -> None:
    violations = layer_violations(GRAPH)
    gone = [
        f"LAYER_ALLOWLIST {e}: no longer a violation"
        for e in LAYER_ALLOWLIST
        if e not in violations
    ]
    components = [set(c) for c in cycles(GRAPH.edges)]
    for a, b in CYCLE_ALLOWLIST:
        if b not in GRAPH.edges.get(a, set()):
            gone.append(f"CYCLE_ALLOWLIST {(a, b)}: {a} no longer imports {b}")
        elif not any({a, b} <= c for c in components):
            gone.append(f"CYCLE_ALLOWLIST {(a, b)}: no longer closes a cycle")
    assert not gone, "remove these entries from tests/test_architecture.py:\n" + "\n".join(gone)
    assert all(why.startswith("removed by #17 item ") for why in LAYER_ALLOWLIST.values())
    assert all(why.startswith("removed by #17 item ") for why in CYCLE_ALLOWLIST.values())


# ------------------------------------------------------------------------------------------------
# The checker itself, on a made-up package: it sees every kind of import, and it fails


def test_the_graph_sees_lazy_relative_and_type_checking_imports_and_finds_the_cycle(
    tmp_path: Path,
) -> None:
    pkg = tmp_path / "app"
    for folder in (pkg, pkg / "engine", pkg / "web", pkg / "store"):
        folder.mkdir()
        (folder / "__init__.py").write_text("")
    (pkg / "engine" / "core.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "import math\n"
        "from . import maths\n"  # relative, within the core: fine
        "if TYPE_CHECKING:\n"
        "    from app.store.db import Db\n"  # a typing-only import counts
        "def now() -> float:\n"
        "    import time\n"  # a lazy clock read counts
        "    return time.time()\n"
    )
    (pkg / "engine" / "maths.py").write_text("def f() -> None:\n    from app.web import views\n")
    (pkg / "web" / "views.py").write_text("from app.engine.core import now\n")
    (pkg / "store" / "db.py").write_text("")
    g = build_graph(tmp_path)
    assert g.edges["app.engine.core"] == {"app.engine.maths", "app.store.db"}
    assert g.edges["app.engine.maths"] == {"app.web.views"}
    assert g.edges["app.web.views"] == {"app.engine.core"}
    assert "time" in g.external["app.engine.core"] and "math" in g.external["app.engine.core"]
    assert g.where["app.engine.maths", "app.web.views"] == ["app/engine/maths.py:2"]
    assert layer_violations(g) == {
        ("app.engine.core", "app.store.db"): "the core imports only the core",
        ("app.engine.maths", "app.web.views"): "the core imports only the core",
    }
    assert cycles(g.edges) == [["app.engine.core", "app.engine.maths", "app.web.views"]]
    assert cycles(without(g.edges, [("app.web.views", "app.engine.core")])) == []

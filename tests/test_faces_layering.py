"""The faces' layering, read from the import statements (no module is imported or run).

The JSON face (app/api) and the HTML face (app/web) share what they both need through
app/faces; neither imports the other. Across the faces, the fleet view and the server, a module
uses only another module's public names.
"""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parent.parent / "app"
FACE_PACKAGES = ("api", "web", "faces", "fleet")


def _modules(*packages: str) -> list[Path]:
    return sorted(p for pkg in packages for p in (APP / pkg).glob("*.py"))


def _imports(path: Path) -> list[tuple[int, str, str | None, str]]:
    """(line, module, name or None, the local name it is bound to) of every absolute import
    of an ``app`` module."""
    out: list[tuple[int, str, str | None, str]] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out += [(node.lineno, node.module, a.name, a.asname or a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name, None, a.asname or a.name) for a in node.names]
    return [i for i in out if i[1] == "app" or i[1].startswith("app.")]


def _where(path: Path, line: int) -> str:
    return f"{path.relative_to(APP.parent)}:{line}"


def test_the_console_and_the_api_do_not_import_each_other() -> None:
    crossings = []
    for face, other in (("web", "api"), ("api", "web")):
        for path in _modules(face):
            for line, module, name, _ in _imports(path):
                target = f"{module}.{name}" if name else module
                if target == f"app.{other}" or target.startswith(f"app.{other}."):
                    crossings.append(f"{_where(path, line)} imports {target}")
    assert crossings == []


def test_no_face_module_uses_another_modules_private_names() -> None:
    found = []
    for path in [*_modules(*FACE_PACKAGES), APP / "server.py"]:
        tree = ast.parse(path.read_text(), str(path))
        modules: set[str] = set()  # local names bound to app modules
        for line, module, name, bound in _imports(path):
            if name is None:
                if "." not in module or bound != module:  # `import app.x as y`
                    modules.add(bound)
                continue
            if name.startswith("_") and not name.startswith("__"):
                found.append(f"{_where(path, line)} imports {module}.{name}")
            elif (APP.parent / module.replace(".", "/") / f"{name}.py").is_file():
                modules.add(bound)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in modules
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                found.append(f"{_where(path, node.lineno)} uses {node.value.id}.{node.attr}")
    assert found == []

"""The packages' layers (docs/architecture.md, ../shared/DESIGN.md), read from the
source with ``ast``: every import counts, lazy ones inside functions too, and
so does ``importlib.import_module("...")`` with a literal name.

* ``svmap`` imports none of the project's packages;
* ``fingermouse`` and ``walker`` import ``svmap`` of ours, and nothing else;
* nothing outside ``services`` imports ``services``, except the command-line
  entry points (``fingermouse/cli.py``, ``walker/cli.py``), inside functions
  only, and ``fingermouse/client.py``, the old name of ``services.client``.

Also here: the gesture event kinds are declared once (``fingermouse.events``)
and the bus schemas use that declaration; no module of any package is over
1,000 lines, no function in it over 150 (numba kernels excepted).
"""

from __future__ import annotations

import ast
import textwrap
import typing
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("svmap", "fingermouse", "walker", "services")

#: package -> the project's packages it may import (besides itself)
ALLOWED: dict[str, frozenset[str]] = {
    "svmap": frozenset(),
    "fingermouse": frozenset({"svmap"}),
    "walker": frozenset({"svmap"}),
    "services": frozenset({"svmap", "fingermouse", "walker"}),
}
#: command-line entry points: may import ``services`` lazily (inside a function)
ENTRY_POINTS = frozenset({"fingermouse/cli.py", "walker/cli.py"})
#: modules allowed to import ``services`` at any level, by name
REEXPORTS = frozenset({"fingermouse/client.py"})
#: calls whose first argument, a literal string, is a module imported
IMPORT_CALLS = frozenset({"import_module", "find_spec", "__import__"})


def _imports(tree: ast.Module) -> list[tuple[str, int, bool]]:
    """(top-level package, line, at module level) of every import in ``tree``."""
    found: list[tuple[str, int, bool]] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        if isinstance(node, ast.Import):
            found.extend((a.name.split(".")[0], node.lineno, not lazy) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module.split(".")[0], node.lineno, not lazy))
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            arg = node.args[0] if node.args else None
            if name in IMPORT_CALLS and isinstance(arg, ast.Constant):
                if isinstance(arg.value, str):
                    found.append((arg.value.split(".")[0], node.lineno, not lazy))
        inner = lazy or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        for child in ast.iter_child_nodes(node):
            visit(child, inner)

    visit(tree, False)
    return found


def violations(root: Path) -> list[str]:
    """Every import in the packages under ``root`` that breaks a layer rule."""
    bad: list[str] = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=rel)
            for target, line, module_level in _imports(tree):
                if target == package or target not in PACKAGES:
                    continue  # itself, the standard library or a third-party one
                if target in ALLOWED[package]:
                    continue
                if target == "services" and rel in REEXPORTS:
                    continue
                if target == "services" and rel in ENTRY_POINTS and not module_level:
                    continue
                where = "at module level" if module_level else "inside a function"
                bad.append(f"{rel}:{line}: {package} imports {target} ({where})")
    return bad


def test_the_packages_keep_their_layers():
    assert violations(ROOT) == []


def test_the_exempted_files_exist():
    # an exemption for a file that has gone would hide nothing, but says wrong things
    for rel in ENTRY_POINTS | REEXPORTS:
        assert (ROOT / rel).is_file(), rel


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for package in PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text('"""A package."""\n')
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    return tmp_path


GOOD = {
    "svmap/model.py": "import numpy as np\nfrom svmap import inference\n",
    "fingermouse/tracker.py": "from svmap import SVMAP\nfrom fingermouse.model import M\n",
    "walker/hwta.py": "from svmap.model import Node\n",
    "services/serve.py": "import fingermouse.tracker\nfrom walker import capture\n",
    "fingermouse/cli.py": "def main():\n    from services import serve\n",
    "walker/cli.py": "import importlib\ndef main():\n    importlib.import_module('services.x')\n",
    "fingermouse/client.py": "from services.client import Subscriber\n",
    "fingermouse/relative.py": "from . import model\n",
}


def test_the_allowed_edges_pass(tmp_path):
    assert violations(_tree(tmp_path, GOOD)) == []


@pytest.mark.parametrize(
    ("rel", "text", "edge"),
    [
        ("svmap/inference.py", "from fingermouse import model\n", "svmap imports fingermouse"),
        ("svmap/inference.py", "def f():\n    import walker.body\n", "svmap imports walker"),
        ("fingermouse/demo.py", "from services.serve import load_config\n", "imports services"),
        ("fingermouse/demo.py", "def f():\n    from services import bus\n", "imports services"),
        ("fingermouse/x.py", "class A:\n    def f(self):\n        import walker\n", "walker"),
        ("walker/x.py", "import fingermouse.geometry as g\n", "walker imports fingermouse"),
        ("walker/sub/deep.py", "from services import bus\n", "walker imports services"),
        ("fingermouse/x.py", "import importlib\nimport_module('services.bus')\n", "services"),
        ("fingermouse/x.py", "f = lambda: __import__('services')\n", "imports services"),
        ("fingermouse/cli.py", "from services import serve\n", "(at module level)"),
        ("walker/cli.py", "import services.serve\n", "(at module level)"),
    ],
)
def test_a_planted_edge_is_caught(tmp_path, rel, text, edge):
    found = violations(_tree(tmp_path, {**GOOD, rel: text}))
    assert len(found) == 1, found
    assert found[0].startswith(f"{rel}:") and edge in found[0], found


# -- the event kinds, declared once --------------------------------------------------


def _literal_args(annotation: object) -> tuple[object, ...]:
    """The values of a ``Literal`` annotation, through ``X | None``."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Literal:
        return args
    return tuple(v for a in args if a is not type(None) for v in _literal_args(a))


def test_event_kinds_are_declared_once_and_the_schemas_use_them():
    from fingermouse import events as fe
    from services import schemas

    def field(model: type, name: str) -> tuple[object, ...]:
        return _literal_args(model.model_fields[name].annotation)

    assert fe.EVENT_KINDS == (*fe.BUTTON_KINDS, "cursor", *fe.TRACKING_KINDS)
    assert field(schemas.GestureEvent, "kind") == fe.BUTTON_KINDS
    assert field(schemas.GestureEvent, "reason") == fe.RELEASE_REASONS
    assert field(schemas.TrackingEvent, "kind") == fe.TRACKING_KINDS
    assert field(schemas.CursorEvent, "kind") == ("cursor",)
    assert schemas.BUTTON_KINDS is fe.BUTTON_KINDS
    # every library event of every kind is a valid bus event of its topic
    common = {"stream": "s", "seq": 0, "capture_time": 0.0}
    made = {
        **{k: fe.ButtonEvent(kind=k, t=0.0, frame=0, x=1.0, y=2.0) for k in fe.BUTTON_KINDS},
        **{k: fe.TrackingEvent(kind=k, t=0.0, frame=0, x=1.0, y=2.0) for k in fe.TRACKING_KINDS},
        "cursor": fe.CursorEvent(t=0.0, frame=0, x=1.0, y=2.0),
    }
    assert tuple(sorted(made)) == tuple(sorted(fe.EVENT_KINDS))
    topic = {fe.ButtonEvent: "gesture", fe.TrackingEvent: "tracking", fe.CursorEvent: "cursor"}
    for kind, ev in made.items():
        bus_event = schemas.EVENT_MODELS[topic[type(ev)]](**ev.to_json(), **common)
        assert bus_event.kind == kind


def test_no_other_module_spells_out_a_set_of_event_kinds():
    from fingermouse import events as fe

    sets = {frozenset(fe.BUTTON_KINDS), frozenset(fe.TRACKING_KINDS), frozenset(fe.EVENT_KINDS)}
    spelled: list[str] = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel == "fingermouse/events.py":
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Tuple | ast.List | ast.Set):
                    values = [e.value for e in node.elts if isinstance(e, ast.Constant)]
                    if len(values) == len(node.elts) and frozenset(values) in sets:
                        spelled.append(f"{rel}:{node.lineno}: {values}")
    assert spelled == []


# -- sizes: a module a newcomer can read ---------------------------------------------

MAX_MODULE_LINES = 1000
MAX_FUNCTION_LINES = 150


def _is_numba_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """Decorated ``@njit``/``@jit``/``@numba.njit(...)``/``@vectorize``: exempt."""
    for deco in node.decorator_list:
        target = deco.func if isinstance(deco, ast.Call) else deco
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in {"njit", "jit", "vectorize", "guvectorize", "generated_jit"}:
            return True
    return False


@pytest.mark.parametrize("package", PACKAGES)
def test_modules_and_functions_stay_small(package: str) -> None:
    """No module over 1,000 lines and no function over 150 outside numba kernels,
    in every package (issue 13)."""
    too_big: list[str] = []
    for path in sorted((ROOT / package).rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        text = path.read_text(encoding="utf-8")
        if text.count("\n") > MAX_MODULE_LINES:
            too_big.append(f"{rel}: {text.count(chr(10))} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                if length > MAX_FUNCTION_LINES and not _is_numba_kernel(node):
                    too_big.append(f"{rel}:{node.lineno}: {node.name} is {length} lines")
    assert too_big == []

"""The package's layering: no import cycle among its modules, no name shadowing a module.

The import graph is read from the source with :mod:`ast` (nothing is imported): every
``import`` and ``from ... import`` statement anywhere in a module (module level, inside
functions and methods) except under ``if TYPE_CHECKING:``, which never runs: a module
may name the types of a layer above it in annotations (``coding`` names ``Design``)
without depending on it; relative imports resolved against the module's package, and
``from pkg import name`` read as an import of ``pkg.name`` when that is a module of the
package (``from . import bounds`` imports ``bitrate_etc.bounds``), else of ``pkg``.

Importing ``a.b.c`` runs ``a/b/__init__.py`` first, so it is an import of the subpackage
``a.b`` too (``from .coding.quantizer import GUARD`` in ``design`` runs
``coding/__init__``, which imports ``coding.endpoints``), except for the importer's own
enclosing packages (already initialized when it runs) and the top-level package (whose
``__init__`` re-exports the public API: every module would be in a cycle with it; its own
imports are edges as any module's).
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
import types
from collections import deque
from pathlib import Path

import bitrate_etc

PACKAGE = "bitrate_etc"
ROOT = Path(bitrate_etc.__file__).resolve().parent


def modules(root: Path = ROOT, package: str = PACKAGE) -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__.py``)."""
    out: dict[str, Path] = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join([package, *parts])] = path
    return out


def _is_package(name: str, mods: dict[str, Path]) -> bool:
    return name in mods and mods[name].name == "__init__.py"


def _resolve(module: str, level: int, target: str | None, mods: dict[str, Path]) -> str:
    """The absolute name of ``from <level dots><target> import ...`` in ``module``."""
    if level == 0:
        return target or ""
    base = module.split(".")
    if not _is_package(module, mods):
        base = base[:-1]  # a plain module's relative imports start at its package
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join([*base, *([target] if target else [])])


def imports_of(
    module: str, mods: dict[str, Path], source: str | None = None, *, typing: bool = False
) -> set[str]:
    """The modules of the package that ``module`` imports (see the module docstring);
    ``source``: its text, if not the file's; ``typing``: the ``if TYPE_CHECKING:`` imports
    too."""
    if source is None:
        source = mods[module].read_text(encoding="utf-8")
    tree = ast.parse(source, filename=str(mods.get(module, module)))
    out: set[str] = set()

    def add(name: str) -> None:
        # the longest prefix that is a module of the package (``import a.b.c`` of a
        # function-free package still names a.b.c; ``pkg.attr`` is pkg)
        parts = name.split(".")
        while parts:
            cand = ".".join(parts)
            if cand in mods:
                out.add(cand)
                return
            parts.pop()

    def runtime_nodes(node: ast.AST) -> list[ast.AST]:
        """Every node below ``node`` but the bodies of ``if TYPE_CHECKING:``."""
        found: list[ast.AST] = []
        stack = [node]
        while stack:
            n = stack.pop()
            found.append(n)
            if not typing and isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test):
                stack.extend(n.orelse)
                continue
            stack.extend(ast.iter_child_nodes(n))
        return found

    for node in runtime_nodes(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(module, node.level, node.module, mods)
            for alias in node.names:
                full = f"{src}.{alias.name}"
                add(full if full in mods else src)
    # the enclosing subpackages' __init__ of each imported module (see the docstring)
    for t in list(out):
        parts = t.split(".")
        for k in range(2, len(parts)):
            anc = ".".join(parts[:k])
            if anc in mods and not module.startswith(anc + "."):
                out.add(anc)
    out.discard(module)
    return out


def import_graph(*, typing: bool = False) -> dict[str, set[str]]:
    mods = modules()
    return {m: imports_of(m, mods, typing=typing) for m in mods}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module, sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def shortest_cycle(graph: dict[str, set[str]], start: str, within: set[str]) -> list[str]:
    """The shortest cycle through ``start`` inside ``within`` (breadth first)."""
    prev: dict[str, str] = {}
    queue = deque([start])
    seen = {start}
    while queue:
        v = queue.popleft()
        for w in sorted(graph[v] & within):
            if w == start:
                path = [v]
                while path[-1] != start:
                    path.append(prev[path[-1]])
                return [*reversed(path), start]
            if w not in seen:
                seen.add(w)
                prev[w] = v
                queue.append(w)
    return []


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One shortest cycle through each module of each strongly connected component,
    without repeats (rotations of one cycle are one cycle)."""
    out: list[list[str]] = []
    keys: set[tuple[str, ...]] = set()
    for comp in strongly_connected(graph):
        within = set(comp)
        for m in comp:
            cyc = shortest_cycle(graph, m, within)[:-1]
            i = cyc.index(min(cyc))
            key = tuple(cyc[i:] + cyc[:i])
            if key not in keys:
                keys.add(key)
                out.append([*key, key[0]])
    return out


def _short(name: str) -> str:
    return name.removeprefix(PACKAGE + ".").replace(".", "/")


def test_the_graph_reads_relative_and_in_function_imports() -> None:
    """The reader itself: relative imports (one and two dots), ``from . import module``,
    ``from .pkg import name`` (the package), imports in function bodies, and the
    TYPE_CHECKING block (left out)."""
    mods = modules()
    g = import_graph()
    assert "bitrate_etc.coding" in mods and _is_package("bitrate_etc.coding", mods)
    assert _resolve("bitrate_etc.coding.modal", 2, "modal", mods) == "bitrate_etc.modal"
    assert _resolve("bitrate_etc.coding", 1, "wire", mods) == "bitrate_etc.coding.wire"
    assert _resolve("bitrate_etc.design", 1, None, mods) == "bitrate_etc"
    # every edge is a module of the package, and every module is in the graph
    assert set(g) == set(mods)
    assert all(t in mods for ts in g.values() for t in ts)
    # synthetic modules exercising each form
    top = (
        "from __future__ import annotations\n"
        "from typing import TYPE_CHECKING\n"
        "import numpy as np\n"
        "from . import bounds as bd\n"
        "from .coding import Encoder\n"
        "from .coding.modal import ModalScheme\n"
        "import bitrate_etc.flow\n"
        "if TYPE_CHECKING:\n"
        "    from .design import Design\n"
        "def f():\n"
        "    from .rates import x\n"
        "class C:\n"
        "    def m(self):\n"
        "        import bitrate_etc.sweep.store as st\n"
    )
    assert imports_of("bitrate_etc._probe", mods, top) == {
        "bitrate_etc.bounds",
        "bitrate_etc.coding",
        "bitrate_etc.coding.modal",
        "bitrate_etc.flow",
        "bitrate_etc.rates",
        "bitrate_etc.sweep.store",
        "bitrate_etc.sweep",  # its __init__ runs first
    }
    nested = "from ..modal import ModalForm\nfrom .wire import Packet\nfrom .. import rates\n"
    assert imports_of("bitrate_etc.coding._probe", mods, nested) == {
        "bitrate_etc.modal",
        "bitrate_etc.coding.wire",
        "bitrate_etc.rates",
    }
    # and the real files: the in-function and TYPE_CHECKING imports are there
    assert "bitrate_etc.environment" in g["bitrate_etc.result"]
    assert "bitrate_etc.build" in g["bitrate_etc.sweep.report"]
    assert "bitrate_etc.design" not in g["bitrate_etc.coding.endpoints"]  # TYPE_CHECKING only
    assert "bitrate_etc.result" not in g["bitrate_etc.plots"]  # TYPE_CHECKING only
    # importing coding.quantizer runs coding/__init__ (not for coding's own modules)
    assert {"bitrate_etc.coding", "bitrate_etc.coding.quantizer"} <= g["bitrate_etc.build"]
    assert "bitrate_etc.coding" not in g["bitrate_etc.coding.endpoints"]


def test_no_import_cycles() -> None:
    """No module of the package imports itself, directly or through others. The failure
    names each strongly connected group of modules and a shortest cycle through each of
    its modules."""
    g = import_graph()
    found = cycles(g)
    groups = strongly_connected(g)
    assert not found, (
        "import cycles:\n"
        + "\n".join("  " + " -> ".join(_short(m) for m in c) for c in found)
        + "\nin the groups: "
        + "; ".join("{" + ", ".join(_short(m) for m in comp) + "}" for comp in groups)
    )


def test_no_import_cycles_with_the_typing_imports() -> None:
    """Neither through the ``if TYPE_CHECKING:`` imports: a module names in annotations only
    the types of the layers below it (the design record below its building and the coding
    schemes that adapt it; the results below the figures)."""
    g = import_graph(typing=True)
    found = cycles(g)
    assert not found, "import cycles through typing imports:\n" + "\n".join(
        "  " + " -> ".join(_short(m) for m in c) for c in found
    )
    assert "bitrate_etc.design" in g["bitrate_etc.coding.modal"]  # the TYPE_CHECKING one
    assert "bitrate_etc.build" not in g["bitrate_etc.design"]


def test_no_public_name_shadows_a_submodule() -> None:
    """A public attribute of ``bitrate_etc`` that is not a module must not carry the name
    of one of its submodules (``from .simulate import simulate`` makes
    ``bitrate_etc.simulate`` the function and hides the module from attribute access)."""
    subs = {m.name for m in pkgutil.iter_modules(bitrate_etc.__path__)}
    pkg = importlib.import_module(PACKAGE)
    names = set(getattr(pkg, "__all__", ())) | {n for n in vars(pkg) if not n.startswith("_")}
    shadowed = sorted(
        n for n in names if n in subs and not isinstance(getattr(pkg, n, None), types.ModuleType)
    )
    assert not shadowed, "public names shadowing a submodule: " + ", ".join(
        f"bitrate_etc.{n} ({type(getattr(pkg, n)).__name__}) vs bitrate_etc/{n}"
        + ("/" if (ROOT / n).is_dir() else ".py")
        for n in shadowed
    )


#: The layers of docs/architecture.md, bottom to top: a module imports from its own layer or
#: those below (``SimulationResult.plot`` reaches up to the figures, lazily: :data:`UPWARD`).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "_lazy", "_linalg", "_numba", "_jit_ops", "_version", "environment", "verdict"),
    ("plant", "channel", "bounds", "conditions", "checks", "rates", "disturbance", "modal"),
    ("result",),
    ("coding", "policies"),
    ("calculator", "schemes", "design", "triggers", "experiment"),
    ("build",),
    ("network", "network.frame", "network.nodes", "network.emulator", "network.clock",
     "network.udp", "network.errors"),
    ("_jit_layout", "flow", "numerical", "_jit_kernels", "jit", "events", "kernel", "loop",
     "threshold_loop", "timetriggered"),
    ("comparison", "report", "paper", "plots", "export", "sweep", "examples", "warm_kernels",
     "network.runtime", "network.node", "network.roles", "network.processes", "network.launcher",
     "network.budget"),
    ("cli",),
)  # fmt: skip
UPWARD: set[tuple[str, str]] = set()


def _layer_of(module: str) -> int | None:
    """The layer of a module: the longest listed prefix of its dotted name."""
    name = module.removeprefix(PACKAGE + ".")
    best: tuple[int, int] | None = None
    for i, layer in enumerate(LAYERS):
        for entry in layer:
            hit = name == entry or name.startswith(entry + ".")
            if hit and (best is None or len(entry) > best[1]):
                best = (i, len(entry))
    return None if best is None else best[0]


def test_imports_go_down_the_layers() -> None:
    g = import_graph()
    unassigned = [m for m in g if m != PACKAGE and _layer_of(m) is None]
    assert unassigned == [], f"modules without a layer in docs/architecture.md: {unassigned}"
    up = [
        f"{_short(m)} (layer {_layer_of(m)}) imports {_short(d)} (layer {_layer_of(d)})"
        for m, deps in sorted(g.items())
        if m != PACKAGE
        for d in sorted(deps)
        if d != PACKAGE and (m, d) not in UPWARD and (_layer_of(d) or 0) > (_layer_of(m) or 0)
    ]
    assert up == [], "imports up the layers:\n" + "\n".join(up)


def private_uses(module: str, mods: dict[str, Path], source: str | None = None) -> list[str]:
    """The private names (one leading underscore) of other modules of the package that
    ``module`` reads: ``from m import _name`` (``_name`` not itself a module) and
    ``alias._name`` for an imported module ``alias``; ``source``: its text, if not the file's."""
    if source is None:
        source = mods[module].read_text(encoding="utf-8")
    tree = ast.parse(source)
    bound: dict[str, str] = {}  # a local name -> the module of the package it is
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in mods and alias.asname:
                    bound[alias.asname] = alias.name
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(module, node.level, node.module, mods)
            for alias in node.names:
                full = f"{src}.{alias.name}"
                if full in mods:
                    bound[alias.asname or alias.name] = full
                elif alias.name.startswith("_") and not alias.name.startswith("__"):
                    out.append(f"{_short(src)}.{alias.name}")
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in bound
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
            and f"{bound[node.value.id]}.{node.attr}" not in mods
        ):
            out.append(f"{_short(bound[node.value.id])}.{node.attr}")
    return sorted(set(out))


def test_no_module_reads_another_modules_private_names() -> None:
    """A module uses the public names of the others (``loop.start_loop``, not
    ``loop._start``); private modules (``_linalg``, ``cli._app``) are modules, not names."""
    mods = modules()
    probe = (
        "from .. import loop as _loop\n"
        "from ..kernel import _performance, result_of\n"
        "from .. import _linalg\n"
        "x = _loop._start, _loop.simulate, _linalg.inf_norm\n"
    )
    assert private_uses("bitrate_etc.network._probe", mods, probe) == [
        "kernel._performance",
        "loop._start",
    ]
    found = {m: private_uses(m, mods) for m in mods}
    found = {m: names for m, names in found.items() if names}
    assert not found, "private names read across modules:\n" + "\n".join(
        f"  {_short(m)}: {', '.join(names)}" for m, names in sorted(found.items())
    )

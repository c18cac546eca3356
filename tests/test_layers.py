"""The layer rule of docs/architecture.md, checked on the source (not by importing it).

Every module of the avis namespace is parsed; each ``import`` / ``from ... import``
of an avis module (also inside functions, but not under ``if TYPE_CHECKING:``) is an
edge. The test fails on an edge that points up the layers, on an import circle, and on
a private name (``_x``) imported from another module.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"avis": "src/avis", "avis.harness": "harness", "avis.controllers": "controllers",
            "avis.fmu_src": "fmu_src", "avis.build_scripts": "build_scripts"}

#: (module prefix, layer): a module may import only from its own layer or a lower one.
#: The longest matching prefix decides.
LAYERS = (
    ("avis.physics", 0),
    ("avis", 1),  # the package itself re-exports the core
    ("avis.errors", 1), ("avis.spectra", 1), ("avis.plots", 1),
    ("avis.identification", 2),
    ("avis.diagnosis", 3),
    ("avis.fmu_src", 4), ("avis.build_scripts", 4),
    ("avis.harness", 5),       # the co-simulation engine: masters, FMU instances, SSP
    ("avis.controllers", 6),   # designs and controller FMUs (their check runs the engine)
    ("avis.paper_figures", 7), ("avis.main_job", 7), ("avis.sweep", 7),
    ("avis.cli", 8),
)


def _layer_or_none(module: str) -> int | None:
    best, level = "", None
    for prefix, n in LAYERS:
        if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > len(best):
            best, level = prefix, n
    return level


def layer_of(module: str) -> int:
    level = _layer_or_none(module)
    if level is None:
        raise AssertionError(f"module {module} has no layer: add it to LAYERS and to "
                             "docs/architecture.md")
    return level


def modules() -> dict[str, Path]:
    out = {}
    for package, folder in PACKAGES.items():
        for path in (ROOT / folder).rglob("*.py"):
            parts = [p for p in path.relative_to(ROOT / folder).with_suffix("").parts
                     if p != "__init__"]
            out[".".join([package, *parts])] = path
    return out


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                skip.update(id(n) for n in ast.walk(child))
    return skip


def import_graph():
    mods = modules()
    edges: dict[str, set[str]] = defaultdict(set)
    private: list[str] = []
    for name, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        skip = _type_checking_nodes(tree)
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name in mods:
                        edges[name].add(alias.name)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[:len(base) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if not target.startswith("avis"):
                    continue
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    if sub in mods:  # "from pkg import submodule"
                        edges[name].add(sub)
                        continue
                    if target in mods and target != name:
                        edges[name].add(target)
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        private.append(f"{name}: from {target} import {alias.name}")
    return mods, edges, private


def _cycles(edges: dict[str, set[str]], nodes) -> list[list[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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

    for v in nodes:
        if v not in index:
            visit(v)
    return out


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_every_module_has_a_layer(graph):
    mods, _, _ = graph
    assert len(mods) > 50  # the walk found the tree (117 modules today)
    unplaced = sorted(m for m in mods if _layer_or_none(m) is None)
    assert not unplaced, ("modules with no layer (add them to LAYERS and to "
                          "docs/architecture.md):\n" + "\n".join(unplaced))
    assert _layer_or_none("numpy.linalg") is None  # a module outside avis has none


def test_no_import_points_up_the_layers(graph):
    _, edges, _ = graph
    bad = sorted(f"{a} (layer {layer_of(a)}) imports {b} (layer {layer_of(b)})"
                 for a, targets in edges.items() for b in targets if layer_of(b) > layer_of(a))
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_no_import_circles(graph):
    mods, edges, _ = graph
    cycles = _cycles(edges, mods)
    assert not cycles, "import circles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_no_private_names_cross_modules(graph):
    _, _, private = graph
    assert not private, "private names imported from another module:\n" + "\n".join(private)


def test_the_rule_catches_a_bad_edge():
    """The checker itself: a physics module importing the harness is caught."""
    edges = {"avis.physics.table": {"avis.harness.master"}}
    assert layer_of("avis.harness.master") > layer_of("avis.physics.table")
    assert _cycles({"a": {"b"}, "b": {"a"}}, ["a", "b"]) == [["a", "b"]]
    assert edges  # the edge above would be reported by test_no_import_points_up_the_layers


# ----------------------------------------------------------------------------- local imports
#: packages a function may import locally: each is heavy to import (seconds measured with
#: ``python -X importtime``) or needed by one feature only, so a module that merely might
#: use it does not pay for it on import.
LAZY_IMPORTS = {
    "matplotlib": "figures only; pyplot takes ~0.6 s to import",
    "control": "python-control takes ~2 s to import; only designs and LTI files need it",
    "fmpy": "the FMI importer: only code that reads or runs an FMU (physics stays FMI-free)",
    "lxml": "SSP XML only (a dependency of fmpy, not of avis)",
    "dask": "a sweep on a cluster only",
    "distributed": "a sweep on a cluster only (~0.5 s to import)",
    "pyarrow": "the sweep's Parquet results only",
    "pyuff": "UFF campaign files only",
    "pythonfmu": "building or running a pythonfmu FMU only",
    "libcosimpy": "optional (test extra): the libcosim cross-check only",
    "ziglang": "optional (cross extra): Windows and macOS binaries only",
    "scipy.io": "MATLAB .mat files only",
    "scipy.signal": "~1 s to import; filters and Welch estimates only",
    "scipy.linalg": "~0.4 s to import; avis.physics (imported by `avis --help`) needs it "
                    "only to discretise",
    "scipy.special": "one special function of one effect",
    "scipy.optimize": "~0.5 s to import; fits only",
    "scipy.stats": "~0.55 s to import; one normal quantile of the claim rule",
}
#: modules whose function-local imports are all allowed: the commands import their
#: implementation when they run, so that ``avis --help`` stays fast
LAZY_MODULES = ("avis.cli",)


def _is_lazy(full_name: str) -> bool:
    return any(full_name == p or full_name.startswith(p + ".") for p in LAZY_IMPORTS)


def local_imports(mods: dict[str, Path]) -> list[str]:
    """``path:line module`` of every import inside a function that is neither of an
    allow-listed package nor in a lazy module."""
    bad = []
    for name, path in sorted(mods.items()):
        if any(name == m or name.startswith(m + ".") for m in LAZY_MODULES):
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        seen: set[int] = set()
        for function in ast.walk(tree):
            if not isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(function):
                if id(node) in seen or not isinstance(node, (ast.Import, ast.ImportFrom)):
                    continue
                seen.add(id(node))
                if isinstance(node, ast.Import):
                    targets = [alias.name for alias in node.names]
                elif node.level:
                    targets = ["." * node.level + (node.module or "")]
                else:  # "from scipy import signal" imports scipy.signal
                    targets = [f"{node.module}.{alias.name}" for alias in node.names]
                    targets = [node.module if _is_lazy(node.module) else t for t in targets]
                for target in targets:
                    if not _is_lazy(target):
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno} {target}")
    return bad


def test_imports_are_at_module_top(graph):
    """A function imports only an allow-listed heavy or optional package (LAZY_IMPORTS, one
    reason each) or lives in avis.cli; everything else is imported at the module's top,
    where a reader sees what the module depends on."""
    mods, _, _ = graph
    bad = local_imports(mods)
    assert not bad, ("function-local imports of avis modules or light packages (move them "
                     "to the module's top, or add a heavy package to LAZY_IMPORTS with its "
                     "reason):\n" + "\n".join(bad))


def test_the_local_import_rule_catches_one(tmp_path):
    """The checker itself: a local import of an avis module and of json are caught, one of
    matplotlib and one in a command module are not."""
    source = ("def f():\n    import json\n    from avis.physics import TableModel\n"
              "    import matplotlib.pyplot as plt\n    from scipy import signal\n")
    (tmp_path / "m.py").write_text(source, encoding="utf-8")
    (tmp_path / "c.py").write_text(source, encoding="utf-8")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        bad = local_imports({"avis.harness.m": tmp_path / "m.py", "avis.cli.c": tmp_path / "c.py"})
    finally:
        ROOT = saved
    assert bad == ["m.py:2 json", "m.py:3 avis.physics.TableModel"]

"""The house plan as a test (docs/ARCHITECTURE.md, Layers): every module under selfd/ is parsed
with ast and each of its imports of selfd (lazy and type-only ones too) becomes an edge of the
package graph. The graph has no cycle, and every import goes down a floor: none goes up, and
none goes sideways to another package on its own floor (what two packages both need lives
below them, as the camera, the device and the pose tracks live in selfd/core).

Floors, lowest first; a package imports its own modules and the floors below:

    errors
    core (selfd/core), process            the shared vocabulary; core imports only errors
    world, data/adapters                  the sources
    data (store, pseudo, dataset, prepare)
    models, vo                            the planner; visual odometry of a store's videos
    labelers, train, evaluate             what uses a planner (labelers: VO too) on the data
    stages
    cache, tracking                       services over the stage cache and MLflow
    sweep
    report
    cli                                   every entry point (selfd/cli/, and each __main__.py)

The flow in docs/ARCHITECTURE.md draws tracking after the sweep because runs go from the sweep
into MLflow and then into the report; the imports go the other way round for the sweep, which
writes its runs through tracking as prepare writes stores through data/store, so tracking is a
floor below it here.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import selfd

ROOT = Path(selfd.__file__).parent
FLOORS = [("errors",), ("core", "process"), ("world", "data.adapters"), ("data",), ("models", "vo"),
          ("labelers", "train", "evaluate"), ("stages",), ("cache", "tracking"), ("sweep",), ("report",), ("cli",)]
FLOOR = {unit: i for i, units in enumerate(FLOORS) for unit in units}
# modules kept at an old import path that only re-export a ground-floor module
ALIASES = {"selfd.data.schema": "core"}
# (importing unit, imported unit) pairs allowed against the floors, each with why; none now
KNOWN: dict[tuple[str, str], str] = {}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def unit(module: str) -> str:
    """The floor plan's name of a module: its package, data/adapters apart, cli for entry points."""
    if module in ALIASES:
        return ALIASES[module]
    parts = module.split(".")[1:]
    if not parts:
        return "core"  # selfd/__init__.py
    if parts[-1] == "__main__":
        return "cli"
    return "data.adapters" if parts[:2] == ["data", "adapters"] else parts[0]


def package(unit_name: str) -> str:
    return unit_name.split(".")[0]


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every selfd import in the file, wherever it stands."""
    tree, found = ast.parse(path.read_text(), str(path)), []
    base = module_name(path).split(".")
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            # `from selfd.x import y` may name a module (selfd.x.y) or a name in selfd.x
            parent = ".".join(base[:len(base) - node.level + (path.name == "__init__.py")] + [node.module or ""])
            module = node.module if node.level == 0 else parent.strip(".")
            found += [(node.lineno, f"{module}.{a.name}" if f"{module}.{a.name}" in MODULES else module)
                      for a in node.names]
    return [(line, m) for line, m in found if m == "selfd" or m.startswith("selfd.")]


MODULES = {module_name(p) for p in ROOT.rglob("*.py")}


def edges() -> list[tuple[str, int, str, str]]:
    """(file, line, importing unit, imported unit) of every import between units."""
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        source = unit(module_name(path))
        for line, module in imports(path):
            target = unit(module)
            if target != source:
                out.append((str(path.relative_to(ROOT.parent)), line, source, target))
    return out


def test_every_package_has_a_floor():
    units = {unit(module_name(p)) for p in ROOT.rglob("*.py")}
    assert units <= set(FLOOR), f"packages without a floor in FLOORS: {sorted(units - set(FLOOR))}"


def against_floors(found: list[tuple[str, int, str, str]]) -> list[str]:
    """The imports of `found` (as edges() gives them) that go up a floor or sideways on one."""
    wrong = []
    for f, line, src, dst in found:
        if FLOOR[dst] >= FLOOR[src] and (src, dst) not in KNOWN:
            up = FLOOR[dst] > FLOOR[src]
            where = f"floor {FLOOR[dst]} above {FLOOR[src]}" if up else f"both on floor {FLOOR[src]}"
            wrong.append(f"{f}:{line} ({src} imports {dst}, {where})")
    return wrong


def test_every_import_goes_down_a_floor():
    wrong = against_floors(edges())
    assert not wrong, "imports against the floors:\n" + "\n".join(wrong)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph as [a, b, ..., a], or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [node, nxt] if nxt in path else path + [node, nxt]
            if nxt not in state and (cycle := visit(nxt, path + [node])):
                return cycle
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start, [])):
            return cycle
    return None


def test_the_package_graph_has_no_cycle():
    graph: dict[str, set[str]] = {}
    for _, _, src, dst in edges():
        if package(src) != package(dst):
            graph.setdefault(package(src), set()).add(package(dst))
    cycle = find_cycle(graph)
    assert cycle is None, "package cycle: " + " -> ".join(cycle)


def test_the_checks_can_fail():
    """The cycle finder finds a planted cycle; planted imports up a floor and sideways fail."""
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}}) is None
    assert FLOOR[unit("selfd.sweep.single")] > FLOOR[unit("selfd.train.loop")]
    planted = [("vo/x.py", 1, "vo", "labelers"), ("evaluate/x.py", 2, "evaluate", "train"),
               ("core/x.py", 3, "core", "process"), ("labelers/x.py", 4, "labelers", "vo")]
    assert [w.split(" ")[0] for w in against_floors(planted)] == ["vo/x.py:1", "evaluate/x.py:2", "core/x.py:3"]
    assert unit("selfd.train.__main__") == "cli" and unit("selfd.data.adapters.waymo") == "data.adapters"


def test_an_alias_only_re_exports_the_ground_floor():
    for module in ALIASES:
        path = ROOT.parent / (module.replace(".", "/") + ".py")
        assert {unit(m) for _, m in imports(path)} == {"core"}, f"{module} must only re-export selfd.core"


# Start-up (docs/ARCHITECTURE.md): every cell of every table and its stage keys, composed in a fresh
# process, with what a finished table's rerun then reads of the store; none of it loads these.
HEAVY = ("torch", "mlflow", "pandas", "matplotlib", "pyarrow")
COMPOSE = ("import sys; from selfd.sweep.cells import expand; from selfd.sweep.run import all_finished; "
           "cells = expand(['+table=all', 'profile=smoke']); "
           "keys = {n.key for c in cells for n in c.plan.nodes.values()}; "
           "all_finished(cells, 'sqlite:///' + sys.argv[1]); "
           "print(len(cells), len(keys), *sorted(m for m in %r if m in sys.modules))" % (HEAVY,))


def test_composing_every_cell_and_its_keys_loads_no_torch_mlflow_or_pandas(tmp_path):
    db = tmp_path / "mlflow.db"
    db.write_bytes(b"")  # an empty file: sqlite reads it as a database without tables
    done = subprocess.run([sys.executable, "-c", COMPOSE, str(db)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    cells, keys, *loaded = done.stdout.split()
    assert int(cells) > 50 and int(keys) > 100 and loaded == []

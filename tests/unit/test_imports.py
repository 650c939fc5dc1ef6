"""The package's import graph, read from the source (ast, imports inside functions included): it has
no cycles, and no module imports a module of a higher layer. And every exception class of the
package is defined in the leaf fluidsweep/errors.py.

The layers, lowest first; a module may import its own layer and the layers below:

 1. errors, _jitcache, progress: leaves that import nothing of the package.
 2. schema: the checked tables of keys that the scene and the study file share.
 3. scene (and the built-in scenes), sizes: the validated input, the pour's geometry it checks and
    the radii of its size distribution.
 4. physics, dem.records: the force laws as pure functions, and the named records the kernels take
    (a leaf of types that materials, coupling and dem share, whatever package holds it).
 5. materials, numbers: constants and dimensionless numbers derived from a scene and the laws.
 6. gas: the grid and its solvers, which know nothing of particles.
 7. coupling: void fraction, interpolation and the gas forces on particles (gas and the drag law).
 8. dem: particle arrays, neighbours, forces and the integrator, whose step applies the gas forces
    that coupling froze at the last gas step (DESIGN.md: the integrator is dem's).
 9. parallel: the communicator, slabs, ghosts and halos, over the kernels of dem, gas and coupling
    (all MPI lives here; the launcher too).
10. io: run files, snapshots, checkpoints (of dem's and gas's states), tables.
11. analysis: measures of runs and studies (mixing, packing, u_mf, derived tables) and the report's
    figures, read through io.
12. engine.simulation, parallel.simulation: the stepper, and the parallel stepper that composes it.
13. engine: the time loop, the run directory and its records; it picks the stepper.
14. sweep, bench, verify: studies, benchmarks and verification studies, each through the engine.
15. cli and the package itself (fluidsweep/__init__: the public `run` and `Scene`).

A module's layer is that of the longest entry of LAYERS that names it or a package above it. Imports
made by name at run time (importlib) are not seen; the CLI's, at the top, cannot go up.
"""

from __future__ import annotations

import ast
import builtins
import functools
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "fluidsweep"
LAYERS = (
    ("errors", "_jitcache", "progress"),
    ("schema",),
    ("scene", "scenes", "sizes"),
    ("physics", "dem.records"),
    ("materials", "numbers"),
    ("gas",),
    ("coupling",),
    ("dem",),
    ("parallel",),
    ("io",),
    ("analysis",),
    ("engine.simulation", "parallel.simulation"),
    ("engine",),
    ("sweep", "bench", "verify"),
    ("cli", ""),  # "": the package's __init__
)


def modules(root: Path) -> dict[str, Path]:
    """Module name -> file, for every .py file of the package under `root`."""
    out = {}
    for path in sorted((root / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


@functools.cache
def import_graph(root: Path = ROOT) -> dict[str, dict[str, str]]:
    """module -> {imported module of the package: "file:line" of its first import}."""
    files = modules(root)

    def target(name: str) -> str:
        while name not in files:  # an attribute of a module, e.g. fluidsweep.__version__
            name = name.rpartition(".")[0]
        return name

    graph = {}
    for name, path in files.items():
        base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        edges = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                start = base[: len(base) - node.level + 1] if node.level else []
                module = ".".join([*start, *([node.module] if node.module else [])])
                found = [f"{module}.{a.name}" if f"{module}.{a.name}" in files else module
                         for a in node.names]
            else:
                continue
            for imported in found:
                if imported.split(".")[0] == PACKAGE and target(imported) != name:
                    edges.setdefault(target(imported), f"{path.relative_to(root)}:{node.lineno}")
        graph[name] = edges
    return graph


def cycles(graph) -> list[frozenset[str]]:
    """The strongly connected groups of two or more modules: each module of one reaches the others."""
    index, low, stack, on_stack, groups = {}, {}, [], set(), []

    def visit(v):  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = set()
            while v not in group:
                group.add(stack.pop())
            on_stack.difference_update(group)
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [frozenset(g) for g in sorted(groups, key=min)]


def named(graph, group: frozenset[str]) -> str:
    """A shortest cycle from the group's first module back to it, and the whole group if larger."""
    start = min(group)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        following = []
        for v in frontier:
            for w in sorted(graph[v]):
                if w == start:
                    text = " -> ".join(paths[v] + [start])
                    return text if len(paths[v]) == len(group) else f"{text} (one circle of {sorted(group)})"
                if w in group and w not in paths:
                    paths[w] = paths[v] + [w]
                    following.append(w)
        frontier = following
    raise AssertionError(f"no cycle through {sorted(group)}")


def layer(module: str) -> int | None:
    """The index in LAYERS of the longest entry naming `module` or a package above it; None if none."""
    rest = module.removeprefix(PACKAGE).removeprefix(".")
    named = [(len(e), i) for i, entries in enumerate(LAYERS) for e in entries
             if rest == e or (e and rest.startswith(e + "."))]
    return max(named)[1] if named else None


@functools.cache
def exception_classes(root: Path = ROOT) -> dict[str, list[str]]:
    """Exception class name -> the modules that define a class of that name."""
    classes = [
        (node.name, {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in node.bases}, name)
        for name, path in modules(root).items()
        for node in ast.walk(ast.parse(path.read_text(), str(path)))
        if isinstance(node, ast.ClassDef)
    ]
    bases = {n for n, v in vars(builtins).items() if isinstance(v, type) and issubclass(v, BaseException)}
    found: dict[str, list[str]] = {}
    while True:  # until no class derives from one found so far
        new = [(c, m) for c, b, m in classes if b & bases and m not in found.get(c, [])]
        if not new:
            return found
        for c, m in new:
            found.setdefault(c, []).append(m)
            bases.add(c)


def problems(root: Path = ROOT) -> tuple[list[str], list[str]]:
    """(cycles, upward imports) of the package under `root`, as messages."""
    graph = import_graph(root)
    bad_cycles = [named(graph, c) for c in cycles(graph)]
    upward = []
    for a, edges in sorted(graph.items()):
        for b, where in sorted(edges.items()):
            if layer(b) > layer(a):
                upward.append(f"{where}: {a} (layer {layer(a) + 1}) imports {b} (layer {layer(b) + 1})")
    return bad_cycles, upward


def test_every_module_has_a_layer():
    unplaced = [m for m in modules(ROOT) if layer(m) is None]
    assert not unplaced, f"modules in no layer: {unplaced}; add them (or their package) to LAYERS"


def test_the_leaves_import_nothing_of_the_package():
    graph = import_graph()
    leaves = {m: sorted(graph[m]) for m in graph if layer(m) == 0}
    assert leaves and not any(leaves.values()), leaves


def test_no_import_cycles():
    bad, _ = problems()
    assert not bad, "import cycles:\n" + "\n".join(bad)


def test_no_import_from_a_lower_layer_to_a_higher_one():
    _, upward = problems()
    assert not upward, "imports of a higher layer (see the layers in this file's docstring):\n" + "\n".join(
        upward
    )


def test_every_exception_class_is_defined_in_errors_py():
    outside = {c: m for c, m in exception_classes().items() if m != [f"{PACKAGE}.errors"]}
    assert not outside, f"define these in {PACKAGE}/errors.py: {outside}"


def test_the_checks_find_an_injected_cycle_upward_import_and_exception(tmp_path):
    """On a copy of the package in which the leaf errors.py imports the scene, and the scene defines
    an exception of its own: all three are reported."""
    shutil.copytree(ROOT / PACKAGE, tmp_path / PACKAGE, ignore=shutil.ignore_patterns("__pycache__"))
    errors, scene = tmp_path / PACKAGE / "errors.py", tmp_path / PACKAGE / "scene.py"
    errors.write_text(errors.read_text() + "\n\ndef _late():\n    from fluidsweep.scene import Scene\n")
    scene.write_text(scene.read_text() + "\n\nclass Stray(SceneError):\n    pass\n")
    assert exception_classes(tmp_path)["Stray"] == [f"{PACKAGE}.scene"]
    (bad, upward), (bad_before, upward_before) = problems(tmp_path), problems()
    new = [b.split(" (")[0] for b in bad if b not in bad_before]
    assert new == ["fluidsweep.errors -> fluidsweep.scene -> fluidsweep.errors"]
    assert [u.split(": ", 1)[1] for u in upward if u not in upward_before] == [
        "fluidsweep.errors (layer 1) imports fluidsweep.scene (layer 3)"
    ]

"""The package's shape: small modules, no import cycle between modules nor between packages
(function-level imports included), no private name imported across modules, and the only
libsumo/TraCI importer is the bridge."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "perl_sumo"
MAX_LINES = 420


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path) -> list[tuple[str, list[str]]]:
    """(imported module, names) of every import in the file, at any depth."""
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert not node.level, f"{path}: use absolute imports"
            found.append((node.module or "", [a.name for a in node.names]))
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for target, names in _imports(name, path):
            if not target.startswith("perl_sumo"):
                continue
            for n in names or [""]:  # `from pkg import module` imports the module
                sub = f"{target}.{n}"
                dep = sub if sub in mods else target
                if dep in mods and dep != name:
                    graph[name].add(dep)
    return graph


def test_modules_are_small():
    long = {n: len(p.read_text().splitlines()) for n, p in _modules().items()}
    assert {n: k for n, k in long.items() if k > MAX_LINES} == {}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle a depth-first search meets in ``graph`` (each as the path that closes it)."""
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycles.append([*stack[stack.index(dep) :], dep])
            elif dep not in state:
                visit(dep, [*stack, dep])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    return cycles


def test_no_import_cycle():
    graph = _graph()
    # a package's __init__ importing its own modules is not a cycle of roles
    for name in graph:
        graph[name] = {d for d in graph[name] if not name.startswith(d + ".")}
    assert _cycles(graph) == []


def _package(module: str) -> str:
    """The top-level package of a module: ``perl_sumo.sim.sumo.plant`` -> ``sim``; a module
    directly in ``perl_sumo`` (``errors``, ``io``, ``cli``) is its own layer."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_no_import_cycle_between_packages():
    """The layers (``scenario``, ``platoon``, ``control``, ``sim``, ``experiments``, ...) import
    one another one way only: a cycle between two packages hides behind acyclic modules."""
    packages: dict[str, set[str]] = {}
    for name, deps in _graph().items():
        src = _package(name)
        packages.setdefault(src, set())
        packages[src] |= {_package(d) for d in deps} - {src, ""}
    packages.pop("", None)
    assert _cycles(packages) == []


def test_the_bottom_layer_imports_no_loop_package():
    """``platoon`` (state, plant interface, vehicle model) is shared by plants and controllers:
    it imports neither of them, nor anything above."""
    deps = {d for name, ds in _graph().items() if _package(name) == "platoon" for d in ds}
    assert {_package(d) for d in deps} <= {"platoon", "scenario", "errors"}, sorted(deps)


def test_records_sit_below_experiments_and_analysis():
    """``records`` (status, record schema, its reader and the summary builder) is what both
    ``experiments`` and ``analysis`` import; it imports neither, and ``analysis`` imports
    nothing of ``experiments``."""
    graph = _graph()
    records = {d for name, ds in graph.items() if _package(name) == "records" for d in ds}
    assert {_package(d) for d in records} <= {"records", "errors", "io"}, sorted(records)
    analysis = {d for name, ds in graph.items() if _package(name) == "analysis" for d in ds}
    assert not {d for d in analysis if _package(d) == "experiments"}, sorted(analysis)


def test_no_private_name_across_modules():
    bad = []
    for name, path in _modules().items():
        for target, names in _imports(name, path):
            if target.startswith("perl_sumo") and target != name:
                bad += [f"{name} imports {target}.{n}" for n in names if n.startswith("_")]
    assert bad == []


def test_only_the_bridge_imports_libsumo_and_traci():
    users = sorted(
        name
        for name, path in _modules().items()
        for target, _ in _imports(name, path)
        if target.split(".")[0] in ("libsumo", "traci")
    )
    assert set(users) <= {"perl_sumo.sim.sumo.bridge"}, users


def test_sumo_tests_fail_rather_than_skip_without_sumo():
    """SUMO is a hard dependency: a broken install must fail the tests, not skip them."""
    users = [
        p.name
        for p in sorted((ROOT / "tests").glob("*.py"))
        if p.name != Path(__file__).name
        if 'importorskip("sumolib")' in p.read_text() or 'importorskip("libsumo")' in p.read_text()
    ]
    assert users == []

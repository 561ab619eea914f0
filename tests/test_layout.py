"""The package layout: dependencies run one way (core <- sizing <- study; paper and peers
on top), and there is no import cycle between modules.

Read from the source with ``ast`` (every ``import`` and ``from ... import``, also those
inside functions), so a dependency counts wherever it is written.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "ccl_opt"

#: Layers, lowest first. A module may import only its own layer and the layers listed
#: in ALLOWED for it. The facade (ccl_opt/__init__.py), the CLI and _version are "top".
CORE = {"array", "laws", "model", "integrator", "compile", "ideal", "simulation", "processes", "executor",
        "_version"}
ALLOWED = {
    "core": {"core"},
    "sizing": {"core", "sizing"},
    "study": {"core", "sizing", "study"},
    "paper": {"core", "sizing", "study", "paper"},
    "peers": {"core", "peers"},
    "top": {"core", "sizing", "study", "paper", "peers", "top"},
}


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer(mod: str) -> str:
    parts = mod.split(".")
    if parts == ["ccl_opt"] or parts[1] in ("cli", "__main__"):
        return "top"
    if parts[1] in CORE:
        return "core"
    if parts[1] in ("sizing", "study", "paper", "peers"):
        return parts[1]
    raise AssertionError(f"{mod}: a module outside the known layers; add it to tests/test_layout.py")


def imports_of(path: Path, mod: str, modules: set[str]) -> set[str]:
    """Every ccl_opt module imported by the file (relative imports resolved). ``from P
    import m`` of a module m counts as an import of P.m, not of the package P."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "ccl_opt"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "ccl_opt":
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.add(sub if sub in modules else target)
    return out


def graph() -> dict[str, set[str]]:
    files = {module_name(p): p for p in PKG.rglob("*.py")}
    g = {}
    for mod, path in files.items():
        g[mod] = {t for t in imports_of(path, mod, set(files)) if t in files and t != mod}
    return g


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    """A cycle of the directed graph as a list of nodes, or None."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour = {v: WHITE for v in g}
    stack: list[str] = []

    def visit(v):
        colour[v] = GREY
        stack.append(v)
        for w in sorted(g.get(v, ())):
            if colour.get(w, BLACK) == GREY:
                return stack[stack.index(w):] + [w]
            if colour.get(w) == WHITE:
                c = visit(w)
                if c:
                    return c
        stack.pop()
        colour[v] = BLACK
        return None

    for v in sorted(g):
        if colour[v] == WHITE:
            c = visit(v)
            if c:
                return c
    return None


def test_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle_between_modules():
    g = graph()
    assert len(g) > 20, "the walk found too few modules"
    # the facade imports everything by design; a cycle through it is still a cycle
    # when a module imports the facade, which the layer rules forbid below
    inner = {k: {v for v in vs if v != "ccl_opt"} for k, vs in g.items() if k != "ccl_opt"}
    assert find_cycle(inner) is None, f"import cycle: {' -> '.join(find_cycle(inner))}"


@pytest.mark.parametrize("mod", sorted(graph()))
def test_dependencies_run_one_way(mod):
    g = graph()
    own = layer(mod)
    for target in g[mod]:
        assert layer(target) in ALLOWED[own], (
            f"{mod} ({own} layer) imports {target} ({layer(target)} layer); "
            f"the {own} layer may import only {sorted(ALLOWED[own])}")


def test_every_package_says_what_it_owns_and_may_import():
    for init in PKG.rglob("__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
        assert doc and len(doc.split()) >= 15, f"{init}: a package docstring of a few lines is missing"
        if init.parent != PKG:
            assert "may import" in doc.lower(), f"{init}: the docstring should say what the package may import"


def test_the_symbolic_model_knows_no_solver():
    text = (PKG / "model.py").read_text(encoding="utf-8")
    for word in ("nlpsol", "ipopt", "integrator(", "rootfinder"):
        assert word not in text.lower(), f"model.py mentions {word!r}: the model must know no solver"


# -- private names and the order inside core ------------------------------------------------
#: private names imported across modules today, in files of other work in progress: this
#: list may only shrink (a test below fails on an entry that no longer occurs, and on any
#: new private import)
KNOWN_PRIVATE: set = set()


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(source: str, mod: str, modules: set[str]) -> set[tuple[str, str, str]]:
    """(importer, module, name) of every private name of another ccl_opt module that
    ``source`` (the text of module ``mod``) imports (``from M import _x``) or reads
    through an imported module (``import ccl_opt.m as M; M._x``)."""
    tree = ast.parse(source)
    pkg = mod if mod in PACKAGES else mod.rpartition(".")[0]
    aliases: dict[str, str] = {}
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = node.module or ""
            if node.level:
                base = pkg.split(".")
                target = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else []))
            if target.split(".")[0] != "ccl_opt":
                continue
            for a in node.names:
                if f"{target}.{a.name}" in modules:
                    aliases[a.asname or a.name] = f"{target}.{a.name}"
                elif _private(a.name) and target != mod:
                    out.add((mod, target, a.name))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "ccl_opt" and a.asname:
                    aliases[a.asname] = a.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and _private(node.attr) and aliases[node.value.id] != mod):
            out.add((mod, aliases[node.value.id], node.attr))
    return out


PACKAGES = {module_name(p) for p in PKG.rglob("__init__.py")}


def all_private_uses() -> set[tuple[str, str, str]]:
    files = {module_name(p): p for p in PKG.rglob("*.py")}
    out = set()
    for mod, path in files.items():
        out |= private_uses(path.read_text(encoding="utf-8"), mod, set(files))
    return out


def test_the_private_name_check_finds_planted_uses():
    mods = {"ccl_opt.a", "ccl_opt.b", "ccl_opt.p"}
    src = ("from ccl_opt.b import _hidden, shown\nfrom ccl_opt import b as B\nimport ccl_opt.p as P\n"
           "B._inner()\nP._x\nB.__name__\n")
    assert private_uses(src, "ccl_opt.a", mods) == {("ccl_opt.a", "ccl_opt.b", "_hidden"),
                                                     ("ccl_opt.a", "ccl_opt.b", "_inner"),
                                                     ("ccl_opt.a", "ccl_opt.p", "_x")}
    assert private_uses("from ccl_opt.a import _own\n", "ccl_opt.a", mods) == set()


def test_no_private_name_is_imported_across_modules():
    found = all_private_uses()
    new = sorted(found - KNOWN_PRIVATE)
    assert not new, f"private names used across modules (make them public or keep them inside): {new}"
    gone = sorted(KNOWN_PRIVATE - found)
    assert not gone, f"no longer used across modules, remove from KNOWN_PRIVATE: {gone}"


#: the core modules, lowest first: a core module imports only core modules below it (the
#: modules of the simulation package in the order of SIMULATION, its facade on top)
CORE_ORDER = ["_version", "array", "compile", "processes", "laws", "model", "integrator", "ideal", "simulation",
              "executor"]
SIMULATION = ["hermite", "kernels", "events", "loop", "outputs", "step_control", "deploy", "lockstep", "ensemble"]


def _core_rank(mod: str) -> tuple[int, int]:
    parts = mod.split(".")
    top = CORE_ORDER.index(parts[1])
    if parts[1] == "simulation":
        return top, (SIMULATION.index(parts[2]) if len(parts) > 2 else len(SIMULATION))
    return top, 0


def test_the_order_inside_core():
    assert set(CORE_ORDER) == CORE
    g = graph()
    for mod, targets in sorted(g.items()):
        if layer(mod) != "core" or mod == "ccl_opt":
            continue
        for t in targets:
            if layer(t) == "core" and t != "ccl_opt":
                assert _core_rank(t) < _core_rank(mod), (
                    f"{mod} imports {t}: in core, a module imports only the modules below it "
                    f"({' < '.join(CORE_ORDER)}; simulation: {' < '.join(SIMULATION)})")


def test_no_module_of_the_simulation_package_is_over_600_lines():
    for p in (PKG / "simulation").glob("*.py"):
        lines = len(p.read_text(encoding="utf-8").splitlines())
        assert lines <= 600, f"{p.name}: {lines} lines; expected <= 600 (one job per module)"
    assert {p.stem for p in (PKG / "simulation").glob("*.py")} == set(SIMULATION) | {"__init__"}


def test_no_duplicated_code_inside_the_simulation_package():
    import shutil
    import subprocess

    if shutil.which("duplicates") is None:
        pytest.skip("the duplicates tool is not installed here")
    out = subprocess.run(["duplicates", "--repo", str(PKG / "simulation")], capture_output=True, text=True,
                         timeout=120).stdout
    assert out.splitlines()[0].startswith("no duplicates"), out

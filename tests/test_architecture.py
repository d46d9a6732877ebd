"""The shape of the code: layers that import only downwards, no cycle, small modules that say what they own.

The import graph is read from the source with ``ast`` (every import statement, at module
level and inside functions), so a lazy import cannot hide an upward dependency.
"""

import ast
from pathlib import Path




ROOT = Path(__file__).resolve().parent.parent
COMMON = ROOT / "common"
# bottom to top; a module may import its own layer and the ones below
LAYERS = ["model", "hal", "core", "settings", "runtime", "experiments"]
MAX_LINES = 400


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(COMMON.rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from pkg import submodule" depends on the submodule, else on the module
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod for a in node.names]
        else:
            continue
        out.update(t for t in targets if t.split(".")[0] == "common")
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    g = {}
    for name, path in mods.items():
        deps = set()
        for t in imports_of(name, path, known):
            while t not in known and "." in t:  # an attribute of a module: the module
                t = t.rpartition(".")[0]
            if t in known and t != name:
                deps.add(t)
        g[name] = deps
    return g


def layer(name: str) -> int | None:
    parts = name.split(".")
    if len(parts) < 2 or parts[1] not in LAYERS:
        return None
    return LAYERS.index(parts[1])


def test_the_layers_are_subpackages_and_common_has_no_flat_modules():
    assert sorted(p.name for p in COMMON.iterdir() if p.is_dir() and (p / "__init__.py").exists()) == sorted(LAYERS)
    assert [p.name for p in COMMON.glob("*.py")] == ["__init__.py"]


def test_imports_point_down_the_layers_only():
    bad = []
    for name, deps in graph().items():
        mine = layer(name)
        for d in deps:
            theirs = layer(d)
            if mine is None or theirs is None:
                if d != "common":
                    bad.append(f"{name} -> {d} (outside the layers)")
            elif theirs > mine:
                bad.append(f"{name} ({LAYERS[mine]}) imports {d} ({LAYERS[theirs]})")
    assert not bad, "\n".join(bad)


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of the graph (its modules, the first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for d in sorted(g.get(n, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(g):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_there_is_no_import_cycle():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_graph_reader_sees_a_planted_upward_import_and_cycle(tmp_path):
    # the checks above could pass by reading nothing: show them one of each
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from ..experiments import plot\n")
    deps = imports_of("common.model.m", src, {"common.experiments.plot"})
    assert deps == {"common.experiments.plot"}
    assert layer("common.model.m") < layer("common.experiments.plot")
    # a cycle of three modules of one layer, one of its imports inside a function
    files = {"a": "from . import b\n", "b": "from .c import thing\n", "c": "def f():\n    from .a import x\n"}
    known = {f"common.core.{n}" for n in files}
    g = {}
    for n, text in files.items():
        (tmp_path / f"{n}.py").write_text(text)
        g[f"common.core.{n}"] = {d for d in imports_of(f"common.core.{n}", tmp_path / f"{n}.py", known) if d in known}
    assert find_cycle(g) == ["common.core.a", "common.core.b", "common.core.c", "common.core.a"]
    del g["common.core.c"]  # the cycle broken: none found
    assert find_cycle(g) is None


def test_no_module_is_long_and_each_says_what_it_owns():
    for name, path in modules().items():
        text = path.read_text()
        assert len(text.splitlines()) <= MAX_LINES, f"{name}: {len(text.splitlines())} lines"
        assert ast.get_docstring(ast.parse(text)), f"{name} has no opening docstring"


def test_the_daemons_packages_are_thin():
    for pkg in ("master", "slave"):
        total = sum(len(p.read_text().splitlines()) for p in (ROOT / pkg).glob("*.py"))
        assert total <= 20, f"{pkg}/ has {total} lines: its logic belongs in common/"


def test_importing_the_settings_does_not_import_a_device_backend():
    import subprocess
    import sys
    code = ("import sys, common.settings.build, common.settings.cli, common.experiments.cli; "
            "print(sorted(m for m in sys.modules if m in ('common.hal.sim.plant', 'common.hal.openhaptics')))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"

"""The seams: plant_sitl never imports the wire's meaning from offboard, and the daemon's
modules never import plant_sitl or offline_sim (only simulating commands do, lazily). The
two products are separate: the SITL (plant_sitl) never imports the offline simulators
(offline_sim), which take only the plant model from plant_sitl. No module imports itself
round a circle, counting imports inside functions. The daemon never loads numba."""
import ast
import subprocess
import sys

import pytest

from tests.conftest import REPO

# what plant_sitl may take from offboard: pure laws, transport plumbing, config schema and
# data helpers, and what every program shares (usage errors, --version: offboard.program)
# -- never frames, thrust mapping, setpoint or mode encoding, the daemon
PLANT_ALLOWED = ("offboard.control", "offboard.transport", "offboard.config", "offboard.schema",
                 "offboard.trajectory", "offboard.metrics", "offboard.plots", "offboard.program")
LAZY_OK_DIRS = ("offboard/commands/", "offboard/benchmarks/")
# what the offline simulators take from plant_sitl: the plant model, not the SITL
OFFLINE_PLANT_ALLOWED = ("plant_sitl.dynamics", "plant_sitl.disturbance")
PACKAGES = ("offboard", "plant_sitl", "offline_sim")


def _imports(path):
    """(module, is_top_level) for every import in a file."""
    tree = ast.parse(path.read_text(), str(path))
    out = []
    functions = (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)

    def walk(node, top):
        for n in ast.iter_child_nodes(node):
            if isinstance(n, ast.Import):
                out.extend((a.name, top) for a in n.names)
            elif isinstance(n, ast.ImportFrom):
                mod = n.module or ""
                if n.level:   # relative import: resolve against the file's package
                    pkg = path.relative_to(REPO).with_suffix("").parts[:-n.level]
                    mod = ".".join(pkg + ((mod,) if mod else ()))
                out.append((mod, top))
                out.extend((f"{mod}.{a.name}", top) for a in n.names)
            # module-level if/try/class bodies run at import; function bodies do not
            walk(n, top and not isinstance(n, functions))
    walk(tree, True)
    return out


def _files(pkg):
    return sorted((REPO / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", _files("plant_sitl"), ids=lambda p: str(p.relative_to(REPO)))
def test_plant_sitl_imports_only_allowed_offboard_modules(path):
    for mod, _ in _imports(path):
        # bare "offboard" comes with its names ("from offboard import x" -> offboard.x)
        if mod.startswith("offboard."):
            assert mod.startswith(PLANT_ALLOWED), f"{path.relative_to(REPO)} imports {mod}"


@pytest.mark.parametrize("path", _files("offboard"), ids=lambda p: str(p.relative_to(REPO)))
def test_offboard_never_imports_plant_sitl_at_module_level(path):
    rel = str(path.relative_to(REPO))
    for mod, top in _imports(path):
        if mod.split(".")[0] in ("plant_sitl", "offline_sim"):
            assert not top, f"{rel} imports {mod} at module level"
            assert rel.startswith(LAZY_OK_DIRS), f"{rel} imports {mod} (only commands may, lazily)"


@pytest.mark.parametrize("path", _files("offline_sim"), ids=lambda p: str(p.relative_to(REPO)))
def test_offline_simulators_import_only_laws_schema_data_and_the_plant_model(path):
    for mod, _ in _imports(path):
        if mod.startswith("offboard."):
            assert mod.startswith(PLANT_ALLOWED), f"{path.relative_to(REPO)} imports {mod}"
        if mod == "plant_sitl" or mod.startswith("plant_sitl."):
            assert mod.startswith(OFFLINE_PLANT_ALLOWED), f"{path.relative_to(REPO)} imports {mod}"


@pytest.mark.parametrize("path", _files("plant_sitl"), ids=lambda p: str(p.relative_to(REPO)))
def test_the_sitl_never_imports_the_offline_simulators(path):
    for mod, _ in _imports(path):
        assert mod.split(".")[0] != "offline_sim", f"{path.relative_to(REPO)} imports {mod}"


def _module_name(path):
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph():
    """module -> the package modules it imports anywhere in its file (functions included);
    ``from pkg import name`` counts as importing pkg.name when that is a module."""
    mods = {_module_name(p): p for pkg in PACKAGES for p in _files(pkg)}
    graph = {}
    for m, p in mods.items():
        deps = set()
        for mod, _ in _imports(p):
            while mod and mod not in mods:
                mod = mod.rpartition(".")[0]
            if mod and mod != m and not m.startswith(mod + "."):  # a package's own __init__
                deps.add(mod)
        graph[m] = deps
    return graph


def find_cycle(graph):
    """One import circle as a list of modules, or None."""
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state:
                c = visit(d)
                if c:
                    return c
        stack.pop()
        state[m] = 2
        return None
    for m in sorted(graph):
        if m not in state:
            c = visit(m)
            if c:
                return c
    return None


def test_no_import_circle_among_the_modules():
    assert find_cycle(import_graph()) is None, " -> ".join(find_cycle(import_graph()))


def test_the_circle_finder_sees_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    g = import_graph()
    g["offboard.control.compile"] = g["offboard.control.compile"] | {"offline_sim.kernel"}
    assert find_cycle(g) is not None


def test_the_daemons_modules_do_not_load_numba():
    """Importing every module the daemon runs (offboard, without the simulating commands and
    benchmarks) leaves numba unloaded: the laws are marked, not compiled, at import."""
    mods = [_module_name(p) for p in _files("offboard")
            if not str(p.relative_to(REPO)).startswith(LAZY_OK_DIRS) and p.name != "__main__.py"]
    code = ("import importlib, sys\n"
            f"for m in {mods!r}:\n"
            "    try:\n        importlib.import_module(m)\n"
            "    except ImportError as e:\n"
            "        if 'matplotlib' not in str(e) and 'serial' not in str(e): raise\n"
            "import offboard.commands.run\n"
            "sys.exit(3 if 'numba' in sys.modules else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, ("numba was imported" if r.returncode == 3 else "") + r.stdout + r.stderr


def test_the_rule_checker_sees_violations(tmp_path):
    """The AST scan is not vacuous: it finds top-level, nested and relative imports."""
    f = REPO / "offboard" / "_tmp_rule_probe.py"
    try:
        f.write_text("import offline_sim.sim\nif True:\n    from plant_sitl import dynamics\n"
                     "def g():\n    import plant_sitl\nfrom . import frames\n")
        got = _imports(f)
    finally:
        f.unlink()
    assert ("offline_sim.sim", True) in got and ("plant_sitl", True) in got
    assert ("plant_sitl", False) in got and ("offboard.frames", True) in got


def test_importing_the_whole_offboard_package_does_not_load_plant_sitl():
    mods = [".".join(p.relative_to(REPO).with_suffix("").parts) for p in _files("offboard")]
    mods = [m[:-len(".__init__")] if m.endswith(".__init__") else m for m in mods
            if not m.endswith("__main__")]
    code = ("import importlib, sys\n"
            f"for m in {mods!r}:\n"
            "    try:\n        importlib.import_module(m)\n"
            "    except ImportError as e:\n"
            "        if 'matplotlib' not in str(e) and 'serial' not in str(e) and 'dask' not in str(e): raise\n"
            "bad = sorted(m for m in sys.modules if m == 'plant_sitl' or m.startswith('plant_sitl.'))\n"
            "print(bad)\nsys.exit(1 if bad else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr

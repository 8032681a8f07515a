"""The seams: plant_sitl never imports the wire's meaning from offboard, and the daemon's
modules never import plant_sitl (only simulating commands do, lazily)."""
import ast
import subprocess
import sys

import pytest

from tests.conftest import REPO

# what plant_sitl may take from offboard: pure laws, transport plumbing, config schema and
# data helpers -- never frames, thrust mapping, setpoint or mode encoding, the daemon
PLANT_ALLOWED = ("offboard.control", "offboard.transport", "offboard.config", "offboard.schema",
                 "offboard.trajectory", "offboard.metrics", "offboard.plots")
LAZY_OK_DIRS = ("offboard/commands/", "offboard/benchmarks/")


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
        if mod == "plant_sitl" or mod.startswith("plant_sitl."):
            assert not top, f"{rel} imports {mod} at module level"
            assert rel.startswith(LAZY_OK_DIRS), f"{rel} imports {mod} (only commands may, lazily)"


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

"""The dependency rule of architecture §7, checked on the source (ast) and on a clean interpreter.

shared package ``supcov`` ← process packages (``agent``, ``world``, ``supervisor``, ``recorder``) ← ``supcov.app``.
Process packages never import each other; pure cores use numpy only (no Zenoh, msgpack, asyncio,
MCAP, no files); nothing in ``supcov`` outside ``supcov.app`` imports a process package.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROCESS = ("agent", "world", "supervisor", "recorder")
TRANSPORT = ("zenoh", "msgpack", "asyncio", "mcap")
# Modules that must be pure: every process package's core and its helpers, and supcov's math.
PURE = ["agent/core.py", "world/core.py", "supervisor/core.py", "supervisor/modes.py", "supcov/planners.py", "supervisor/motion.py",
        "supervisor/lawnmower.py", "supcov/field.py", "supcov/grid.py", "supcov/transition.py",
        "supcov/reference.py", "supcov/control.py", "supcov/unicycle.py", "supcov/strategy.py",
        "supcov/messages.py", "supcov/keys.py", "supcov/bus.py"]
FILE_MODULES = {"io", "os", "pathlib", "shutil", "tempfile", "pickle", "shelve", "sqlite3", "tomllib", "json", "csv",
                "gzip", "zipfile", "tarfile", "mmap", "socket"}
FILE_CALLS = {"open", "read_text", "write_text", "read_bytes", "write_bytes", "tofile", "fromfile", "loadtxt",
              "savetxt", "genfromtxt", "savez", "savez_compressed", "memmap", "mkdir", "unlink"}
NP_FILE_FUNCS = {"load", "save"}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path, me: str | None = None) -> set[str]:
    """Absolute names of every module imported anywhere in the file (also inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    me = me or module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)   # `from pkg import module`
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "__import__":
            if node.args and isinstance(node.args[0], ast.Constant):
                out.add(str(node.args[0].value))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
                node.func.attr == "import_module" and node.args and isinstance(node.args[0], ast.Constant):
            out.add(str(node.args[0].value))
    return {m for m in out if m}


def top(name: str) -> str:
    return name.split(".")[0]


def sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


ALL = [p for pkg in ("supcov",) + PROCESS for p in sources(pkg)]


def test_import_parser_sees_what_it_must(tmp_path):
    """The checks below are only as good as this parser: nested, relative and dynamic imports count."""
    f = tmp_path / "mod.py"
    f.write_text("from . import x\nfrom ..y import z\nimport numpy as np\n"
                 "def g():\n    import zenoh\n    from msgpack import packb\n    __import__('mcap')\n")
    got = imports_of(f, me="agent.sub.mod")
    assert {"agent.sub", "agent.sub.x", "agent.y", "agent.y.z", "numpy", "zenoh", "msgpack", "mcap"} <= got
    assert {"numpy", "supcov.control", "supcov.field"} <= imports_of(ROOT / "agent" / "core.py")


def test_sources_found():
    names = {module_name(p) for p in ALL}
    assert {"agent.core", "world.core", "supervisor.core", "supcov.field", "supcov.app.engine"} <= names
    for rel in PURE:
        assert (ROOT / rel).is_file(), rel


@pytest.mark.parametrize("pkg", PROCESS)
def test_process_packages_do_not_import_each_other(pkg):
    others = set(PROCESS) - {pkg}
    for path in sources(pkg):
        bad = {m for m in imports_of(path) if top(m) in others}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


@pytest.mark.parametrize("pkg", PROCESS)
def test_process_packages_do_not_import_the_launcher(pkg):
    for path in sources(pkg):
        bad = {m for m in imports_of(path) if m == "supcov.app" or m.startswith("supcov.app.")}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)} (the launcher sits above it)"


def test_shared_package_imports_no_process_package_outside_app():
    for path in sources("supcov"):
        if "app" in path.relative_to(ROOT / "supcov").parts[:1]:
            continue
        bad = {m for m in imports_of(path) if top(m) in PROCESS}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


@pytest.mark.parametrize("rel", PURE)
def test_pure_core_imports_no_transport_and_does_no_file_io(rel):
    path = ROOT / rel
    imported = imports_of(path)
    bad = {m for m in imported if top(m) in TRANSPORT}
    assert not bad, f"{rel} imports {sorted(bad)}"
    files = {m for m in imported if top(m) in FILE_MODULES}
    assert not files, f"{rel} imports file-system modules {sorted(files)}"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            assert name not in FILE_CALLS, f"{rel}:{node.lineno} calls {name}()"
            if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in ("np", "numpy"):
                assert f.attr not in NP_FILE_FUNCS, f"{rel}:{node.lineno} calls np.{f.attr}()"
        if isinstance(node, (ast.AsyncFunctionDef, ast.Await, ast.AsyncWith, ast.AsyncFor)):
            pytest.fail(f"{rel}:{node.lineno} uses async: pure cores are synchronous")


def internal_closure(start: str, graph: dict[str, set[str]]) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(graph.get(m, ()))
    return seen


def test_pure_cores_do_not_reach_transport_through_other_modules():
    """Transitively over project modules: a pure core never pulls in zenoh/msgpack/asyncio/mcap."""
    names = {module_name(p): p for p in ALL}
    graph = {}
    for name, path in names.items():
        deps = set()
        for m in imports_of(path):
            # Resolve `from pkg import x` to the module x when it is one, else to pkg.
            while m and m not in names and "." in m:
                m = m.rpartition(".")[0]
            if m in names:
                deps.add(m)
                parts = m.split(".")
                deps.update(".".join(parts[:i]) for i in range(1, len(parts)) if ".".join(parts[:i]) in names)
        graph[name] = deps
    for rel in PURE:
        mod = module_name(ROOT / rel)
        for dep in internal_closure(mod, graph):
            bad = {m for m in imports_of(names[dep]) if top(m) in TRANSPORT}
            assert not bad, f"{mod} reaches {dep}, which imports {sorted(bad)}"


def test_pure_cores_load_without_transport_in_a_clean_interpreter():
    mods = [module_name(ROOT / rel) for rel in PURE]
    code = ("import json, sys\n"
            + "".join(f"import {m}\n" for m in mods)
            + f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {list(TRANSPORT)!r})))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_no_import_cycles_between_packages():
    """Package-level graph (supcov, supcov.app, agent, world, supervisor, recorder) is acyclic: shared ← process ← app."""
    def layer(mod: str) -> str:
        if mod == "supcov.app" or mod.startswith("supcov.app."):
            return "app"
        return top(mod)

    edges = set()
    for path in ALL:
        a = layer(module_name(path))
        for m in imports_of(path):
            b = layer(m)
            if b in ("supcov", "app") + PROCESS and b != a:
                edges.add((a, b))
    rank = {"supcov": 0, "agent": 1, "world": 1, "supervisor": 1, "recorder": 1, "app": 2}
    for a, b in edges:
        assert rank[a] > rank[b], f"{a} imports {b}: against the layering shared ← process ← app"

"""The house rules of docs/architecture.md, checked on the source tree.

- Stages import downward only: a package imports only packages of a lower layer (or the
  foundation modules), never one beside or above it.
- No import cycles between modules, counting imports inside functions and type-only imports.
- No module over 600 lines.
- The torch-free stages stay torch-free at import.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "simview"

#: Foundation modules: importable from everywhere, import no stage.
FOUNDATION = {"errors", "io", "perf", "images", "validate", "_version"}

#: Layer of each stage package (docs/architecture.md). A package may import only packages of a
#: strictly lower layer; packages of one layer are independent of each other.
LAYERS = {
    "scene": 1,
    "render": 2,
    "observe": 3,
    "models": 3,
    "data": 4,
    "verify": 4,
    "train": 5,
    "mapping": 5,  # reads recorded frames through data (4), writes scenes (1); eval (8) uses it
    "memory": 6,
    "nav": 7,
    "pipeline": 7,
    "eval": 8,
    "serve": 9,
    "client": 9,
    "cli": 10,
    "__main__": 11,
}

#: Edges the layers allow but the stages' jobs do not (DESIGN.md): memory stores and retrieves,
#: it never renders, loads scenes or places navigation goals.
FORBIDDEN = {"memory": {"scene", "render"}}

MAX_LINES = 600


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports() -> dict[str, set[str]]:
    """Module -> the simview modules it imports (anywhere in the file)."""
    modules = {_module_name(p): p for p in ROOT.rglob("*.py")}
    out: dict[str, set[str]] = {}
    for mod, path in modules.items():
        is_pkg = path.name == "__init__.py"
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    pkg = pkg[: len(pkg) - (node.level - 1)]
                    base = ".".join([*pkg, base] if base else pkg)
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            for name in names:
                # the longest prefix that is a module of ours
                parts = name.split(".")
                while parts and ".".join(parts) not in modules:
                    parts.pop()
                if parts and ".".join(parts) != mod:
                    found.add(".".join(parts))
        out[mod] = found
    return out


def _package(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_package_has_a_layer() -> None:
    pkgs = {_package(m) for m in _imports()} - {""}
    unknown = sorted(p for p in pkgs if p not in LAYERS and p not in FOUNDATION)
    assert not unknown, f"add {unknown} to LAYERS here and to docs/architecture.md"


def test_stages_import_downward_only() -> None:
    bad = []
    for mod, deps in _imports().items():
        src = _package(mod)
        for dep in deps:
            dst = _package(dep)
            if dst in ("", src) or dst in FOUNDATION:
                continue
            if src in FOUNDATION:
                bad.append(f"{mod} -> {dep} (foundation imports a stage)")
            elif LAYERS[dst] >= LAYERS[src] or dst in FORBIDDEN.get(src, ()):
                bad.append(f"{mod} -> {dep} ({src} {LAYERS[src]} -> {dst} {LAYERS[dst]})")
    assert not bad, "imports that do not point down:\n" + "\n".join(sorted(bad))


def test_no_import_cycles() -> None:
    graph = _imports()
    # a package's __init__ re-exporting its own modules is not a cycle of jobs: drop the
    # edges from a package to the modules inside it
    for mod, deps in graph.items():
        graph[mod] = {d for d in deps if not d.startswith(mod + ".")}
    state: dict[str, int] = defaultdict(int)  # 0 new, 1 on stack, 2 done
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state[d] == 1:
                cycles.append(stack[stack.index(d) :] + [d])
            elif state[d] == 0:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if state[m] == 0:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_module_is_too_big() -> None:
    big = {
        str(p.relative_to(ROOT.parent)): n
        for p in ROOT.rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert not big, f"modules over {MAX_LINES} lines (split them by job): {big}"


@pytest.mark.parametrize("package", ["scene", "render", "observe", "eval.metrics", "eval.ari"])
def test_torch_free_stages_do_not_import_torch(package: str) -> None:
    code = f"import sys, simview.{package}; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_no_issue_numbers_in_code_or_help() -> None:
    import re

    pat = re.compile(r"issue[ _-]?\d", re.IGNORECASE)
    files = [*ROOT.rglob("*.py"), *(ROOT.parent / "tests").rglob("*.py")]
    hits = [str(p.relative_to(ROOT.parent)) for p in files if pat.search(p.name)]
    hits += [
        f"{p.relative_to(ROOT.parent)}:{i}"
        for p in files
        if p.name != "test_architecture.py"
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if pat.search(line)
    ]
    assert not hits, f"issue numbers in code, tests or help text: {hits}"


#: The modules allowed to read or write parquet: each format has one owner.
PARQUET_OWNERS = {
    "simview/observe/table.py": "observations.parquet, queries.parquet",
    "simview/memory/files.py": "a memory directory's observations.parquet and instances.parquet",
}


def test_each_table_format_has_one_owner() -> None:
    users = {
        str(p.relative_to(ROOT.parent))
        for p in ROOT.rglob("*.py")
        if "parquet" in p.read_text(encoding="utf-8")
        and any(
            isinstance(n, ast.Import | ast.ImportFrom)
            and any("parquet" in (a.name or "") for a in n.names)
            or isinstance(n, ast.ImportFrom)
            and "parquet" in (n.module or "")
            for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))
        )
    }
    assert users == set(PARQUET_OWNERS), f"parquet read/written outside its owners: {users}"

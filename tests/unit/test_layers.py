"""The house: every import goes down a layer, never up or in a circle, and never hides in a
function.

Layers, bottom to top (a package imports only from its own layer's package or lower ones):

    0  errors, resources, the package root       5  config (experiment and cluster files)
    1  checks, parameters                        6  runner (execute, batch, backends)
    2  material, runs (spec, workspace, engine)  7  study (trials, screening, noise, twin, ...)
    3  fields, doe, report                       8  calibrate (loop, surrogate, posterior)
    4  rigs                                      9  cli, and each rig's own ``cli`` module

No module outside ``calib/rigs/`` imports a rig's package: the core asks the registry.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

CALIB = Path(__file__).resolve().parents[2] / "calib"
RANK = {
    "": 0,
    "errors": 0,
    "resources": 0,
    "checks": 1,
    "parameters": 1,
    "material": 2,
    "runs": 2,
    "fields": 3,
    "doe": 3,
    "report": 3,
    "rigs": 4,
    "config": 5,
    "runner": 6,
    "study": 7,
    "calibrate": 8,
    "cli": 9,
}
#: imports made where they are chosen, each for a reason a cycle is not: the Dask backend needs the
#: optional cluster extra, so it is imported only when asked for
LAZY = {("calib.runner.backends", "calib.runner.backends.dask")}
RIGS = {p.name for p in (CALIB / "rigs").iterdir() if (p / "__init__.py").is_file()}


def _module(path: Path) -> str:
    parts = list(path.relative_to(CALIB.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(imported calib module, at module level?) for every import of calib in the file."""
    tree = ast.parse(path.read_text())
    module = _module(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            names = [f"{source}.{a.name}" for a in node.names]
            targets = [n for n in names if _is_module(n)] or [source]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        for t in targets:
            if t == "calib" or t.startswith("calib."):
                out.append((t, id(node) in top))
    return out


def _is_module(name: str) -> bool:
    p = CALIB.parent / Path(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _rank(module: str) -> int:
    parts = module.split(".")[1:]
    if len(parts) >= 3 and parts[0] == "rigs" and parts[2] == "cli":
        return RANK["cli"]
    return RANK[parts[0] if parts else ""]


def _graph() -> dict[str, list[tuple[str, bool]]]:
    return {_module(p): _imports(p) for p in sorted(CALIB.rglob("*.py"))}


def test_every_package_has_a_layer():
    assert {m.split(".")[1] for m in _graph() if "." in m} <= set(RANK)


def test_imports_go_down_and_stay_at_the_top_of_the_module():
    wrong = []
    for module, imports in _graph().items():
        for target, at_top in imports:
            if not at_top and (module, target) not in LAZY:
                wrong.append(f"{module} imports {target} inside a function")
            own, other = module.split(".")[1:2], target.split(".")[1:2]
            if own != other and _rank(target) > _rank(module):
                wrong.append(
                    f"{module} (layer {_rank(module)}) imports {target} (layer {_rank(target)})"
                )
    assert wrong == []


def test_no_module_outside_the_rigs_imports_a_rig():
    wrong = [
        f"{module} imports {target}"
        for module, imports in _graph().items()
        for target, _ in imports
        if not module.startswith("calib.rigs")
        and target.split(".")[:3] in (["calib", "rigs", r] for r in RIGS)
    ]
    assert wrong == []


def test_there_is_no_circle():
    graph = {
        m: {t if t in _graph_cache() else t.rsplit(".", 1)[0] for t, _ in imports}
        for m, imports in _graph_cache().items()
    }
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if nxt == node or nxt not in graph:
                continue
            if state.get(nxt) == 1:
                cycles.append(" -> ".join([*path[path.index(nxt) :], nxt]))
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert cycles == []


_CACHE: dict = {}


def _graph_cache() -> dict:
    if not _CACHE:
        _CACHE.update(_graph())
    return _CACHE


def test_the_code_is_lint_clean_and_formatted():
    """ruff's checks (the rule set and the 100-column lines of pyproject.toml) and its formatter."""
    ruff = [sys.executable, "-m", "ruff"]
    dirs = [str(CALIB), str(CALIB.parent / "tests"), str(CALIB.parent / "benchmarks")]
    check = subprocess.run([*ruff, "check", "--no-cache", *dirs], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout
    fmt = subprocess.run(
        [*ruff, "format", "--check", "--no-cache", *dirs], capture_output=True, text=True
    )
    assert fmt.returncode == 0, fmt.stdout

"""The package's layers: every import goes down (or stays inside its package), and modules import no cycle.

Floors, lowest first: ``core`` (errors, atomic files, intrinsics), ``grid`` (the CGM), ``io`` (file readers),
``geometry`` (cameras over a road), ``drive`` (road data sets and labels), ``synth`` (simulators), ``models``,
``predict`` (models on new data), ``eval`` (metrics and reports), ``train``, ``cli``. Imports inside functions
count as much as those at the top of a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "freespace"
FLOORS: tuple[str, ...] = (
    "core",
    "grid",
    "io",
    "geometry",
    "drive",
    "synth",
    "models",
    "predict",
    "eval",
    "train",
    "cli",
    "__main__",
)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """The freespace modules ``path`` imports (``from freespace.x import y`` counts ``freespace.x.y`` when it is
    a module, else ``freespace.x``)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "freespace"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "freespace":
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in MODULES else node.module)
    return out


MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(SRC.rglob("*.py"))}
GRAPH: dict[str, set[str]] = {m: {i for i in _imports(p) if i in MODULES and i != m} for m, p in MODULES.items()}


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_package_has_a_floor() -> None:
    packages = {_package(m) for m in MODULES} - {""}
    assert packages <= set(FLOORS), f"packages without a floor in FLOORS: {sorted(packages - set(FLOORS))}"


def test_imports_go_down() -> None:
    upward = []
    for module, targets in GRAPH.items():
        here = _package(module)
        for target in targets:
            there = _package(target)
            if here and there and here != there and FLOORS.index(there) > FLOORS.index(here):
                upward.append(f"{module} -> {target}")
    assert not upward, "imports from a lower floor to a higher one:\n" + "\n".join(sorted(upward))


def _cycle() -> list[str] | None:
    """One import cycle among the modules, or None (the package ``__init__`` re-exports are left out: a package
    importing its own submodules is how it publishes them)."""
    graph = {
        m: {t for t in ts if not (MODULES[m].name == "__init__.py" and t.startswith(m + "."))}
        for m, ts in GRAPH.items()
    }
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                return [*stack[stack.index(t) :], t]
            if t not in state and (found := visit(t)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_no_import_cycles() -> None:
    cycle = _cycle()
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


@pytest.mark.parametrize("module", ["freespace.geometry.camera", "freespace.geometry.lidar"])
def test_geometry_needs_no_point_cloud_types(module: str) -> None:
    assert "freespace.io.cloud" not in GRAPH[module]
    assert not any(t.startswith("freespace.drive") for t in GRAPH[module])

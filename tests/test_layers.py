"""The architecture as a test: the import graph (read with ast) keeps the layers and has no cycle."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# A module may import from its own layer and the layers before it, never from a later one.
LAYERS = ["hsi_cosim.errors", "hsi_cosim.engine", "hsi_cosim.scenario", "hsi_cosim.paper", "hsi_cosim.studies",
          "hsi_cosim.info", "hsi_cosim.cli"]
OUR_PACKAGES = ("components", "fmu_build", "hsi_cosim")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def our_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in OUR_PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The project modules one module imports, at module level or inside functions."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package, one level up per extra dot
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # "from pkg import mod" imports the module pkg.mod; "from mod import name" imports mod
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        found |= {t for t in targets if t in modules}
    return found - {name}


GRAPH = {name: imports(path, name, our_modules()) for name, path in our_modules().items()}


def layer(name: str) -> int | None:
    for k, prefix in enumerate(LAYERS):
        if name == prefix or name.startswith(prefix + "."):
            return k
    return None


def test_the_graph_sees_the_packages():
    assert {"hsi_cosim.engine.master", "hsi_cosim.scenario.loader", "hsi_cosim.paper.system",
            "hsi_cosim.studies.run", "components.controllers", "fmu_build.build"} <= set(GRAPH)
    assert "hsi_cosim.engine.fmu" in GRAPH["hsi_cosim.engine.master"]
    assert "hsi_cosim.scenario.ssp_read" in GRAPH["hsi_cosim.scenario.loader"]


@pytest.mark.parametrize("name", sorted(n for n in GRAPH if n.startswith("hsi_cosim.")))
def test_no_module_imports_a_later_layer(name):
    own = layer(name)
    assert own is not None, f"{name} belongs to no layer; add it to LAYERS"
    later = sorted(t for t in GRAPH[name] if (layer(t) or 0) > own)
    assert not later, f"{name} (layer {LAYERS[own]}) imports {later}"


def test_components_carry_no_host_code():
    """What every FMU carries imports nothing of the host tool or the builder."""
    for name, targets in GRAPH.items():
        if name.startswith("components"):
            assert all(t.startswith("components") for t in targets), (name, targets)


def test_no_import_cycle():
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in sorted(GRAPH):
        if node not in state:
            visit(node, [node])


def test_a_cycle_would_be_found(tmp_path, monkeypatch):
    """The cycle check itself: two modules importing each other fail it."""
    monkeypatch.setitem(GRAPH, "hsi_cosim.engine.graph", GRAPH["hsi_cosim.engine.graph"] | {"hsi_cosim.engine.master"})
    with pytest.raises(pytest.fail.Exception, match="import cycle"):
        test_no_import_cycle()


def test_the_engine_imports_neither_the_builder_nor_a_later_layer():
    """The engine drives any FMU: it knows nothing of how ours are built, of scenarios, the paper or studies."""
    for name, targets in GRAPH.items():
        if name.startswith("hsi_cosim.engine"):
            banned = sorted(t for t in targets if t.startswith(("fmu_build", "hsi_cosim.scenario", "hsi_cosim.paper",
                                                                 "hsi_cosim.studies", "components")))
            assert not banned, f"{name} imports {banned}"


def test_the_command_line_offers_the_masters_algorithms():
    from hsi_cosim.engine import ALGORITHM_NAMES
    from hsi_cosim.engine.algorithms import ALGORITHMS

    assert tuple(ALGORITHMS) == ALGORITHM_NAMES

"""The package's structure (issue 39): modules of at most 450 lines, no private name
imported across modules, and imports that run one way through the layers."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "granular_hammer"
MAX_LINES = 450
# each layer may import those before it (and itself), never those after it
LAYERS = ["paper", "units", "law_table", "choices", "precision", "caches", "devices",
          "compile_cache", "physics", "data", "inference", "analysis", "dem", "viz", "cli"]


def _modules():
    return sorted(PACKAGE.rglob("*.py"))


def _imports(path: Path):
    """Every ``granular_hammer`` module that ``path`` imports, at any level of its code,
    with the names it takes from it."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.startswith("granular_hammer"):
            yield node.module, [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("granular_hammer"):
                    yield alias.name, [], node.lineno


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else None


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_is_at_most_450_lines(path):
    assert len(path.read_text().splitlines()) <= MAX_LINES


def test_no_private_name_is_imported_across_modules():
    found = []
    for root in ("src", "notebooks", "benchmarks", "scripts"):
        for path in (ROOT / root).rglob("*.py"):
            for module, names, line in _imports(path):
                private = [n for n in names if n.startswith("_") and n != "__version__"]
                if private or any(part.startswith("_") and part != "__init__"
                                  for part in module.split(".")):
                    found.append(f"{path.relative_to(ROOT)}:{line}: {module} {private}")
    assert not found, "\n".join(found)


def test_layers_import_one_way():
    found = []
    for path in _modules():
        own = _layer("granular_hammer." + ".".join(path.relative_to(PACKAGE).with_suffix("")
                                                   .parts))
        if own is None:  # the top-level __init__: lazy names only
            continue
        for module, _, line in _imports(path):
            other = _layer(module)
            if other is not None and LAYERS.index(other) > LAYERS.index(own):
                found.append(f"{path.relative_to(PACKAGE)}:{line}: {own} imports {module}")
    assert not found, "\n".join(found)

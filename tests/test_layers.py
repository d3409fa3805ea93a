"""The layers of the README's architecture table: each subpackage imports only these."""

import ast
from pathlib import Path

import salientvo

PACKAGE = Path(salientvo.__file__).parent
#: the subpackages each subpackage may import (besides itself), as the README's table says
ALLOWED = {
    "geometry": set(),
    "optim": {"geometry"},
    "nn": set(),
    "models": {"nn"},
    "vo": {"geometry", "optim", "nn", "models"},
    "data": {"geometry"},
    "viz": {"geometry", "vo"},
    "train": {"geometry", "optim", "nn", "vo", "data"},
    "eval": {"geometry", "nn", "vo", "data", "viz"},
    "cli": {"geometry", "optim", "nn", "models", "vo", "data", "viz", "train", "eval"},
}


def _imported_subpackages(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            parts = name.split(".")
            if parts[0] == "salientvo" and len(parts) > 1:
                found.add(parts[1])
    return found


def test_each_layer_imports_only_the_layers_before_it():
    wrong = []
    for layer, allowed in ALLOWED.items():
        for path in sorted((PACKAGE / layer).rglob("*.py")):
            extra = _imported_subpackages(path) - allowed - {layer, "__init__"}
            extra = {e for e in extra if (PACKAGE / e).is_dir()}
            if extra:
                wrong.append(f"{path.relative_to(PACKAGE)} imports {sorted(extra)}")
    assert not wrong, "\n".join(wrong)


def test_every_subpackage_is_placed_in_a_layer():
    subpackages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert subpackages <= set(ALLOWED), subpackages - set(ALLOWED)

"""The import rules of the layered tree (docs/design.md, "Layers and folders"): `gesturecast.model` never imports
`gesturecast.stream`, a layer imports only the layers before it, and `stream/wire` needs only `model/core`."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _imported_modules(path: Path) -> set[str]:
    """Every absolute module name a source file imports, at any depth (lazy imports inside functions too)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_model_never_imports_stream() -> None:
    offenders = {
        str(path.relative_to(REPO)): sorted(
            name for name in _imported_modules(path) if name.startswith("gesturecast.stream")
        )
        for path in sorted((REPO / "model").rglob("*.py"))
    }
    offenders = {path: names for path, names in offenders.items() if names}
    assert offenders == {}


def test_the_rule_sees_lazy_imports(tmp_path: Path) -> None:
    source = tmp_path / "lazy.py"
    source.write_text("def f():\n    from gesturecast.stream.wire.frame import Frame\n    return Frame\n")
    assert "gesturecast.stream.wire.frame" in _imported_modules(source)


LAYERS = {
    "model": ("core", "geometry", "features", "nets", "inference", "training", "synth", "evaluation"),
    "stream": ("wire", "live", "tools", "commands"),
}


def _layer_of(module: str, package: str) -> str | None:
    """The layer of `package` a dotted module name belongs to, or None when it is outside the package's layers."""
    parts = module.split(".")
    if len(parts) >= 3 and parts[:2] == ["gesturecast", package] and parts[2] in LAYERS[package]:
        return parts[2]
    return None


def test_each_layer_imports_only_the_layers_before_it() -> None:
    backwards = []
    for package, layers in LAYERS.items():
        for layer in layers:
            for path in sorted((REPO / package / layer).rglob("*.py")):
                for name in _imported_modules(path):
                    used = _layer_of(name, package)
                    if used is not None and layers.index(used) > layers.index(layer):
                        backwards.append(f"{path.relative_to(REPO)} imports {name}")
    assert backwards == []


def test_the_wire_layer_needs_only_model_core() -> None:
    beyond = [
        f"{path.relative_to(REPO)} imports {name}"
        for path in sorted((REPO / "stream" / "wire").rglob("*.py"))
        for name in _imported_modules(path)
        if name.startswith("gesturecast.model.") and _layer_of(name, "model") != "core"
    ]
    assert beyond == []

"""The package's layers (docs/design.md, "Layers"): a module imports only from lower layers or from
its own package, so that a change to one stage never reaches into another."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "vcrn"

LAYER = {
    "base": 0,  # errors, yamlfile, params, folders, progress, config
    "core": 1,
    "datasets": 2,
    "odometry": 3,
    "referencing": 3,
    "recognition": 3,
    "network": 3,
    "sim": 3,
    "navigation": 4,
    "evaluation": 5,
    "cli": 6,
    "__main__": 7,
}
BASE_MODULES = {"errors", "yamlfile", "params", "folders", "progress", "config"}
FORBIDDEN = {("navigation", "sim")}
"""Pairs the layer order would allow but the design does not: navigation never sees the simulator."""


def group(module: str) -> str:
    """The layer group of a dotted module name under ``vcrn``."""
    if module == "vcrn":  # the package's own __init__: its version
        return "base"
    top = module.split(".")[1]
    return "base" if top in BASE_MODULES else top


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, dotted name) of every ``vcrn`` module that ``path`` imports, lazy imports included."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "vcrn"]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "vcrn":
            if node.module == "vcrn":  # from vcrn import x: x is a module of the package
                found += [(node.lineno, f"vcrn.{a.name}") for a in node.names]
            else:
                found.append((node.lineno, node.module))
    return found


def module_name(path: Path, src: Path) -> str:
    parts = path.relative_to(src.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def violations(src: Path = SRC) -> list[str]:
    """One line per import against the layers in the package at ``src``."""
    out = []
    for path in sorted(src.rglob("*.py")):
        me = module_name(path, src)
        if me == "vcrn":
            continue
        mine = group(me)
        for line, target in imports(path):
            theirs = group(target)
            if theirs not in LAYER:
                out.append(f"{path.relative_to(src)}:{line}: {target} is in no layer")
            elif theirs == mine:
                continue
            elif LAYER[theirs] >= LAYER[mine] or (mine, theirs) in FORBIDDEN:
                out.append(f"{path.relative_to(src)}:{line}: {mine} must not import {target} ({theirs})")
    return out


def test_every_package_has_a_layer():
    groups = {group(module_name(p, SRC)) for p in SRC.rglob("*.py")}
    assert groups <= set(LAYER), f"packages with no layer: {sorted(groups - set(LAYER))}"


def test_imports_follow_the_layers():
    found = violations()
    assert not found, "imports against the layering:\n" + "\n".join(found)


@pytest.mark.parametrize(
    ("source", "message"),
    [
        ("from vcrn.navigation.navigator import Navigator", "odometry must not import"),
        ("from vcrn.recognition.recognizer import recognize", "odometry must not import"),
        ("import vcrn.cli.app", "odometry must not import"),
    ],
)
def test_a_wrong_import_is_caught(tmp_path, source, message):
    """The check itself fails on a stage importing upwards or sideways."""
    (tmp_path / "vcrn" / "odometry").mkdir(parents=True)
    (tmp_path / "vcrn" / "odometry" / "bad.py").write_text(source + "\n")
    found = violations(tmp_path / "vcrn")
    assert any(message in line for line in found), found

"""The package graph of docs/architecture.md, checked: imports point only downwards.

root (errors, validate, yamlio, lazy) <- recorder <- datasets <- pipeline <- apps; the
viewer uses the root, the recorder and the datasets, and of the apps only the light
`apps.score_table`; the CLI may use anything. Every `import punctures...` of every module
(those under `if TYPE_CHECKING:` too) is read from its source, so a new upward import
fails here before it makes a cycle or drags torch into a light package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "punctures"
SUBPACKAGES = {"recorder", "datasets", "pipeline", "apps", "viewer", "cli"}

ALLOWED: dict[str, set[str]] = {
    "root": set(),
    "recorder": {"root"},
    "datasets": {"root", "recorder"},
    "pipeline": {"root", "recorder", "datasets"},
    "apps": {"root", "recorder", "datasets", "pipeline"},
    "viewer": {"root", "recorder", "datasets", "apps.score_table"},
    "cli": {"root", "recorder", "datasets", "pipeline", "apps", "viewer"},
}


def layer(module: str) -> str:
    """`punctures.recorder.sim.rig` -> `recorder`; the root package's own modules and
    names (`punctures.errors`, `punctures.__version__`) -> `root`."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in SUBPACKAGES else "root"


def imported(tree: ast.AST) -> list[str]:
    """The project modules a module imports (absolute imports; see `relative`)."""
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "punctures":
                names += [f"punctures.{a.name}" for a in node.names]
            elif node.module.startswith("punctures."):
                names.append(node.module)
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names if a.name.split(".")[0] == "punctures"]
    return names


def relative(tree: ast.AST) -> list[str]:
    """Relative imports, which the package does not use, so every import names its layer."""
    return [
        "." * node.level + (node.module or "")
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.level > 0
    ]


def modules() -> list[tuple[str, Path]]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")) + sorted(
        p for link in PACKAGE.iterdir() if link.is_symlink() for p in link.rglob("*.py")
    ):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        found.append((".".join(rel.parts).removesuffix(".__init__"), path))
    return found


def violations() -> list[str]:
    bad = []
    for name, path in modules():
        src = layer(name)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        bad += [f"{name} imports {r} (a relative import)" for r in relative(tree)]
        for target in imported(tree):
            dst = layer(target)
            if dst == src:
                continue
            if dst not in ALLOWED[src] and not any(
                target == a or target.startswith(a + ".")
                for a in (f"punctures.{x}" for x in ALLOWED[src] if "." in x)
            ):
                bad.append(f"{name} imports {target} ({src} -> {dst})")
    return bad


def test_every_part_of_the_package_is_read() -> None:
    layers = {layer(name) for name, _ in modules()}
    assert layers == set(ALLOWED)
    assert len(modules()) > 90


def test_imports_point_only_downwards() -> None:
    assert violations() == []


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from punctures.apps.report import write_report", "apps"),
        ("import punctures.pipeline.detectors", "pipeline"),
        ("from punctures import errors", "root"),
    ],
)
def test_the_checker_sees_an_import(source: str, expected: str) -> None:
    assert [layer(n) for n in imported(ast.parse(source))] == [expected]


def test_the_checker_sees_a_relative_import() -> None:
    assert relative(ast.parse("from ..pipeline import features")) == ["..pipeline"]

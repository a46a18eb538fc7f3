"""Run from a source checkout, the package knows the checkout: its commit and its catalog."""

from __future__ import annotations

import subprocess
from pathlib import Path

from punctures.datasets.catalog import code_version, default_catalog_path

ROOT = Path(__file__).resolve().parent.parent


def test_code_version_names_the_checkouts_commit() -> None:
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"],
        capture_output=True,
        text=True,
        check=False,
    )
    if head.returncode != 0:
        return  # an exported tree without git history has no commit to name
    assert f"(git {head.stdout.strip()}" in code_version()


def test_default_catalog_is_the_checkouts_outside_a_catalog_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert default_catalog_path() == ROOT / "catalog.yaml"
    (tmp_path / "catalog.yaml").write_text("datasets: []\n")
    assert default_catalog_path() == tmp_path / "catalog.yaml"

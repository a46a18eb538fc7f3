"""The layout as tools see it: every import resolves to its file in the checkout.

The sub-packages live in the repository's top-level folders (`recorder/src`, ...) and are
linked into `punctures/`; `make` installs in setuptools' strict editable mode. These tests
run from outside the checkout (as a user's script or an editor's type checker would) and
from its root (where a generic folder name must not shadow an installed package).
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIM_INIT = ROOT / "recorder" / "src" / "sim" / "__init__.py"


def _clean_env() -> dict[str, str]:
    """The environment without search-path overrides, so resolution is the install's own."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MYPYPATH")}


def _python(code: str, cwd: Path) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        env=_clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return done.stdout.strip()


def test_the_simulator_module_file_is_the_checkouts(tmp_path: Path) -> None:
    where = _python("import punctures.recorder.sim as m; print(m.__file__)", tmp_path)
    assert Path(where).resolve() == SIM_INIT


@pytest.mark.skipif(importlib.util.find_spec("mypy") is None, reason="mypy is not installed")
def test_the_type_checker_finds_the_simulator_module(tmp_path: Path) -> None:
    """mypy, run on a user's file outside the checkout, follows `punctures.recorder.sim` to
    `recorder/src/sim/__init__.py` and knows `SimulatedRig` (no 'Cannot find implementation
    or library stub', no `Any`)."""
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import punctures.recorder.sim\n\nreveal_type(punctures.recorder.sim.SimulatedRig)\n"
        "reveal_type(punctures.recorder.open_rig)\n"
    )
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            "--verbose",
            "--follow-imports=silent",
            "--cache-dir",
            str(tmp_path / "mypy-cache"),
            probe.name,
        ],
        cwd=tmp_path,
        env=_clean_env(),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    report = done.stdout + done.stderr
    assert "Cannot find implementation" not in report
    assert done.returncode == 0, report
    revealed = re.search(r'probe\.py:3: note: Revealed type is "(.*)"', done.stdout)
    assert revealed is not None, report
    # the class's constructor, with its module's name: not `Any`
    assert re.fullmatch(r"def \(.*\) -> punctures\.recorder\.sim\.[\w.]*SimulatedRig", revealed[1])
    # a name a package's `__init__` loads lazily is the real object to mypy
    lazy = re.search(r'probe\.py:4: note: Revealed type is "(.*)"', done.stdout)
    assert lazy is not None, report
    assert re.fullmatch(r"def \(.*\) -> punctures\.recorder\.rig\.Rig", lazy[1])
    # mypy's log names the file it parsed for the module
    parsed = re.findall(r"Parsing (\S+) \(punctures\.recorder\.sim\)", done.stderr)
    assert parsed, report
    assert {Path(p).resolve() for p in parsed} == {SIM_INIT}


def test_import_datasets_from_the_checkout_root_is_hugging_faces() -> None:
    """`python -c` puts the current folder first on `sys.path`; the project's `datasets/`
    folder holds no `__init__.py`, so the installed package wins."""
    where = Path(_python("import datasets; print(datasets.__file__)", ROOT))
    assert where.parent.parent.name == "site-packages"
    assert not where.resolve().is_relative_to(ROOT / "datasets")
    assert _python("import datasets; print(hasattr(datasets, 'load_dataset'))", ROOT) == "True"

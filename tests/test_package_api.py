"""Each package's `__init__` is its public API: `__all__`, a docstring, names that resolve.

The names load their modules on first use (`punctures.lazy`); importing a package stays
light (tests/test_import_weight.py). Here: every name in `__all__` is there, is what its
module defines, and shadows no sub-module (an exported function named like its module
would replace the module as the package's attribute).
"""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys

import pytest

PACKAGES = [
    "punctures",
    "punctures.recorder",
    "punctures.recorder.sim",
    "punctures.recorder.serial",
    "punctures.datasets",
    "punctures.pipeline",
    "punctures.viewer",
    "punctures.apps",
]


@pytest.mark.parametrize("name", PACKAGES)
def test_the_package_names_its_api(name: str) -> None:
    package = importlib.import_module(name)
    doc = package.__doc__ or ""
    assert len(doc.split()) > 20
    assert "not built yet" not in doc
    assert package.__all__, f"{name} has an empty __all__"
    assert len(set(package.__all__)) == len(package.__all__)
    submodules = {m.name for m in pkgutil.iter_modules(package.__path__)}
    assert not submodules.intersection(package.__all__), "an exported name shadows a module"
    listed = dir(package)
    for attr in package.__all__:
        assert attr in listed
        value = getattr(package, attr)
        owner = getattr(value, "__module__", None)
        if owner is not None and not isinstance(value, str):  # classes and functions
            assert owner.startswith(name), f"{name}.{attr} comes from {owner}"


def test_a_lazy_name_is_loaded_once_and_an_unknown_name_is_an_attribute_error() -> None:
    code = (
        "import sys, punctures.recorder as r\n"
        "assert 'punctures.recorder.rigs' not in sys.modules\n"
        "first = r.open_rig\n"
        "assert 'punctures.recorder.rigs' in sys.modules\n"
        "assert vars(r)['open_rig'] is first is r.open_rig\n"
        "from punctures.recorder import sim, open_rig\n"
        "assert open_rig is first and sim.__name__ == 'punctures.recorder.sim'\n"
        "try:\n"
        "    r.no_such_name\n"
        "except AttributeError as err:\n"
        "    print(err)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert done.stdout.strip() == "module 'punctures.recorder' has no attribute 'no_such_name'"

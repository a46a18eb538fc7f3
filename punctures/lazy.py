"""Package names that load their module on first use (PEP 562), so importing stays cheap.

A package's `__init__` lists its public API in `__all__`. Names from light modules are
imported eagerly; names whose modules pull heavy dependencies (torch, scipy, scikit-learn,
numba, matplotlib, rerun, pyarrow), or would slow `punctures --help`, are given to
`lazy_exports` instead, and imported under `if TYPE_CHECKING:` so that mypy and editors
see the real objects:

    if TYPE_CHECKING:
        from punctures.pipeline.detectors import Detector
    else:
        __getattr__, __dir__ = lazy_exports(__name__, {"detectors": ["Detector"]})

`punctures.pipeline.Detector` then imports `punctures.pipeline.detectors` the first time
it is read, and is an ordinary attribute from then on.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def lazy_exports(
    package: str, modules: Mapping[str, Sequence[str]]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The `__getattr__` and `__dir__` of `package`, for names held by its sub-modules.

    `modules` maps a sub-module's name (relative to `package`) to the names it provides.
    """
    where = {name: module for module, names in modules.items() for name in names}

    def get_attribute(name: str) -> Any:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        setattr(sys.modules[package], name, value)  # the next read is a plain attribute
        return value

    def list_names() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(where))

    return get_attribute, list_names

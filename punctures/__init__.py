"""softbot-punctures: record, publish, detect and inspect punctures in soft actuators.

The package is split by job, one sub-package per top-level folder of the repository, with
arrows only downwards: `punctures.recorder` (rigs, protocols, the simulator, MCAP
sessions) <- `punctures.datasets` (recipes, Parquet splits, the catalog) <-
`punctures.pipeline` (features, detectors, severity, evaluation) <- `punctures.apps`
(the report, `reproduce`, online diagnosis, recovery); `punctures.viewer` (rerun) reads
recordings and datasets. This root holds what every part shares: `errors` (the errors a
user can cause, `PuncturesError` and its kinds, and their exit codes), `validate`
(configuration checks), `yamlio` (YAML files) and `lazy` (package names loaded on first
use); `punctures.cli` is the command line, on top of everything.

Importing a package loads no heavy dependency (torch, scipy, scikit-learn, matplotlib,
numba, rerun, pyarrow): those load with the modules that use them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from punctures.errors import DamagedData, InvalidInput, PuncturesError

__all__ = ["DamagedData", "InvalidInput", "PuncturesError", "__version__"]

if TYPE_CHECKING:
    __version__: str
else:

    def __getattr__(name: str) -> str:
        """`__version__`, read from the installed metadata on first use: `importlib.metadata`
        costs ~30 ms, and `punctures --help` should not pay it."""
        if name != "__version__":
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        from importlib.metadata import PackageNotFoundError, version

        global __version__
        try:
            __version__ = version("softbot-punctures")
        except PackageNotFoundError:  # running from a source tree that was never installed
            __version__ = "0+unknown"
        return __version__

    def __dir__() -> list[str]:
        return sorted({*globals(), "__version__"})

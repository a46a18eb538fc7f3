"""softbot-punctures: record, publish, detect and inspect punctures in soft actuators.

The package is split by job, one sub-package per top-level folder of the repository:
`punctures.recorder` (rigs, protocols, the simulator), `punctures.datasets`,
`punctures.pipeline` and `punctures.viewer`; `punctures.cli` is the command line.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("softbot-punctures")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]

"""The viewer: recordings, dataset splits and evaluation reports as rerun recordings.

`load_source` resolves a SOURCE (an MCAP file or campaign folder, a dataset split
`NAME@VERSION[:split]` or split file, a report folder) into `ViewData`, narrowed by an
`EpisodeFilter`; `save_view`, `spawn_view` and `serve_view` log it (IMU traces with units,
valve pulses, pressure and tip force, labels, scores against thresholds) to a .rrd file,
the native viewer or the web viewer. See docs/viewer.md.

Inside: `sources` reads SOURCE into the plain dataclasses of `model` (through
`read_mcap`, `read_dataset`, `read_report`) and filters them (`filters`); `view` logs them
as columns (`columns`, entity paths in `paths`) with a layout (`blueprint`); `readback`
reads an .rrd file back. Reading a source loads neither the pipeline's learning packages
nor matplotlib.

Every name loads its module on first use (`punctures.lazy`): rerun only with `view`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from punctures.lazy import lazy_exports

__all__ = ["EpisodeFilter", "ViewData", "load_source", "save_view", "serve_view", "spawn_view"]

if TYPE_CHECKING:
    from punctures.viewer.filters import EpisodeFilter
    from punctures.viewer.model import ViewData
    from punctures.viewer.sources import load_source
    from punctures.viewer.view import save_view, serve_view, spawn_view
else:
    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "filters": ["EpisodeFilter"],
            "model": ["ViewData"],
            "sources": ["load_source"],
            "view": ["save_view", "serve_view", "spawn_view"],
        },
    )

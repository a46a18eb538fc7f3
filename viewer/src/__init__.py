"""Viewer: recordings, dataset splits and evaluation reports shown in rerun (`punctures view`).

`sources.load_source` reads SOURCE into the plain dataclasses of `model` (through
`read_mcap`, `read_dataset`, `read_report`) and filters them (`filters`); `view` logs them
as columns (`columns`, entity paths in `paths`) with a layout (`blueprint`) into an .rrd
file, the native viewer or a served web viewer; `readback` reads an .rrd file back.
Reading a source loads neither the pipeline's learning packages nor matplotlib.
"""

"""`punctures view`: resolve SOURCE, log it, and save, spawn or serve it.

The recording is written with the pinned rerun SDK (`RERUN_VERSION`); a viewer of the
same minor version opens it (`rerun FILE.rrd`). Telemetry of the rerun tools stays off
unless the user turned it on (`TELEMETRY_ENABLED`).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from punctures.errors import InvalidInput
from punctures.viewer.blueprint import OVERLAY_PER_CLASS, build_blueprint
from punctures.viewer.columns import log_episode, log_report
from punctures.viewer.model import ViewData

APPLICATION_ID = "punctures"
RERUN_VERSION = rr.__version__
WEB_PORT = 9090
GRPC_PORT = 9876


@dataclass(frozen=True)
class Output:
    """Exactly one of the three modes."""

    save: Path | None = None
    spawn: bool = False
    serve: bool = False
    web_port: int = WEB_PORT
    grpc_port: int = GRPC_PORT

    def check(self) -> Output:
        chosen = sum([self.save is not None, self.spawn, self.serve])
        if chosen != 1:
            raise InvalidInput("mode", "give exactly one of --save FILE.rrd, --spawn or --serve")
        if self.save is not None:
            if self.save.suffix != ".rrd":
                raise InvalidInput("--save", f"{self.save} should end in .rrd")
            if not self.save.parent.is_dir():
                raise InvalidInput("--save", f"folder {self.save.parent} does not exist")
        if self.spawn and not has_display():
            raise InvalidInput(
                "--spawn",
                "no display here (DISPLAY/WAYLAND_DISPLAY unset); use --save FILE.rrd or --serve",
            )
        return self


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in (
        "darwin",
        "win32",
    )


def rerun_executable() -> str | None:
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else None


def log_view(
    rec: rr.RecordingStream, view: ViewData, progress: Callable[[int, int], None] | None = None
) -> None:
    """Every episode (and the report series) into `rec`, as columns."""
    if view.report is not None:
        log_report(rec, view.report)
    n = len(view.episodes)
    for i, ep in enumerate(view.episodes):
        log_episode(rec, ep)
        if progress is not None and (i + 1 == n or (i + 1) % 200 == 0):
            progress(i + 1, n)


def recording(view: ViewData) -> rr.RecordingStream:
    os.environ.setdefault("TELEMETRY_ENABLED", "false")
    rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
    rec.send_recording_name(f"punctures view {view.title}")
    return rec


def save_view(
    view: ViewData, path: Path, per_class: int = OVERLAY_PER_CLASS, progress=None
) -> Path:
    """Write the view to an `.rrd` file (atomically: a failed run leaves no half file)."""
    tmp = path.with_name(path.name + ".partial")
    rec = recording(view)
    rec.save(tmp, default_blueprint=build_blueprint(view, per_class))
    try:
        log_view(rec, view, progress)
        rec.flush()
        rec.disconnect()
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path


def spawn_view(view: ViewData, per_class: int = OVERLAY_PER_CLASS) -> None:
    rec = recording(view)
    exe = rerun_executable()
    try:
        if exe is None:
            rr.spawn(recording=rec, default_blueprint=build_blueprint(view, per_class))
        else:
            rr.spawn(
                recording=rec,
                default_blueprint=build_blueprint(view, per_class),
                executable_path=exe,
            )
    except Exception as err:  # the viewer binary missing or failing to start
        raise InvalidInput(
            "--spawn", f"could not start the rerun viewer ({err}); use --save FILE.rrd"
        ) from None
    log_view(rec, view)
    rec.flush()


def serve_view(
    view: ViewData,
    out: Callable[[str], None],
    web_port: int,
    grpc_port: int,
    per_class: int = OVERLAY_PER_CLASS,
    wait: bool = True,
) -> str:
    """gRPC server plus the web viewer; prints the address and serves until Ctrl-C."""
    rec = recording(view)
    uri = rec.serve_grpc(grpc_port=grpc_port, default_blueprint=build_blueprint(view, per_class))
    log_view(rec, view)
    rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=uri)
    address = f"http://localhost:{web_port}/?url={uri}"
    out(f"web viewer: {address}")
    out(f"native viewer: rerun {uri}   (rerun-sdk {RERUN_VERSION}); Ctrl-C stops")
    if wait:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            out("stopped")
    return address

"""`punctures view`: resolve SOURCE, log it, and save, spawn or serve it.

The recording is written with the pinned rerun SDK (`RERUN_VERSION`); a viewer of the
same minor version opens it (`rerun FILE.rrd`). Telemetry of the rerun tools stays off
unless the user turned it on (`TELEMETRY_ENABLED`).
"""

from __future__ import annotations

import atexit
import importlib.util
import ipaddress
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import rerun as rr
import rerun.blueprint as rrb

from punctures.errors import InvalidInput, excerpt
from punctures.viewer.blueprint import OVERLAY_PER_CLASS, build_blueprint
from punctures.viewer.columns import log_episode, log_report
from punctures.viewer.model import ViewData

APPLICATION_ID = "punctures"
RERUN_VERSION = rr.__version__
WEB_PORT = 9090
GRPC_PORT = 9876
LOOPBACK = "127.0.0.1"  # servers listen here unless `--bind` exposes them
SERVER_START_S = 60.0  # a loaded machine can take a while to start the rerun binary
SERVER_STOP_S = 30.0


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
    """The rerun binary itself: `RERUN_CLI_PATH` when set (as rerun's own launcher reads
    it), else the one the rerun-sdk wheel ships, else a `rerun` on PATH. Not the wheel's
    `rerun` script: that is a Python launcher running the binary as its child, so
    stopping it would leave the servers running (and listening) after `--serve` ends."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return override
    package = importlib.util.find_spec("rerun_cli")
    if package is not None and package.origin is not None:
        name = "rerun.exe" if sys.platform == "win32" else "rerun"
        exe = Path(package.origin).parent / name
        if exe.exists():
            return str(exe)
    return shutil.which("rerun")


ProgressFn = Callable[[int, int], None]  # (episodes logged, episodes in the view)


def log_view(rec: rr.RecordingStream, view: ViewData, progress: ProgressFn | None = None) -> None:
    """Every episode (and the report series) into `rec`, as columns; `progress` after each."""
    if view.report is not None:
        log_report(rec, view.report)
    n = len(view.episodes)
    for i, ep in enumerate(view.episodes):
        log_episode(rec, ep)
        if progress is not None:
            progress(i + 1, n)


def recording(view: ViewData) -> rr.RecordingStream:
    os.environ.setdefault("TELEMETRY_ENABLED", "false")
    rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
    rec.send_recording_name(f"punctures view {view.title}")
    return rec


def save_view(
    view: ViewData,
    path: Path,
    per_class: int = OVERLAY_PER_CLASS,
    progress: ProgressFn | None = None,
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


def spawn_view(
    view: ViewData, per_class: int = OVERLAY_PER_CLASS, progress: ProgressFn | None = None
) -> None:
    rec = recording(view)
    spawn_viewer(rec, build_blueprint(view, per_class), "--spawn")
    log_view(rec, view, progress)
    rec.flush()


def spawn_viewer(rec: rr.RecordingStream, blueprint: rrb.Blueprint | None, option: str) -> None:
    """Start the native viewer (the venv's rerun binary when there is one) fed by `rec`."""
    if not has_display():
        raise InvalidInput(
            option,
            "no display here (DISPLAY/WAYLAND_DISPLAY unset); use --save FILE.rrd or --serve",
        )
    exe = rerun_executable()
    try:
        if exe is None:
            rr.spawn(recording=rec, default_blueprint=blueprint)
        else:
            rr.spawn(recording=rec, default_blueprint=blueprint, executable_path=exe)
    except Exception as err:  # the viewer binary missing or failing to start
        raise InvalidInput(
            option, f"could not start the rerun viewer ({err}); use --save FILE.rrd"
        ) from None


def serve_view(
    view: ViewData,
    out: Callable[[str], None],
    web_port: int,
    grpc_port: int,
    per_class: int = OVERLAY_PER_CLASS,
    wait: bool = True,
    bind: str = LOOPBACK,
    progress: ProgressFn | None = None,
    ready: Callable[[dict[str, str]], None] | None = None,
) -> str:
    """gRPC server plus the web viewer on `bind` (loopback unless exposed on purpose);
    prints the address and serves until Ctrl-C (with `wait=False`, until this process
    ends).

    The servers are the rerun binary's (`rerun --serve-web --bind ADDRESS`): the SDK's
    own `serve_grpc` and `serve_web_viewer` listen on every interface and take no
    address. This process logs into the server as a client, which buffers the view for
    every viewer that connects later. `ready` gets the two addresses once the view is
    logged, before the servers start waiting.
    """
    host = check_bind(bind)
    server = _start_servers(bind, web_port, grpc_port)
    try:
        uri = f"rerun+http://{_url_host(host)}:{grpc_port}/proxy"
        rec = recording(view)
        rec.connect_grpc(uri, default_blueprint=build_blueprint(view, per_class))
        log_view(rec, view, progress)
        rec.flush()
    except BaseException:
        server.stop()
        raise
    address = f"http://{_url_host(host)}:{web_port}/?url={uri}"
    if ready is not None:  # the view is logged: where it is, before serving
        ready({"web_viewer": address, "grpc": uri})
    out(f"web viewer: {address}")
    out(f"native viewer: rerun {uri}   (rerun-sdk {RERUN_VERSION}); Ctrl-C stops")
    if not wait:
        atexit.register(server.stop)
        return address
    try:
        while server.poll() is None:
            time.sleep(0.5)
        raise InvalidInput("--serve", f"rerun's server stopped (exit {server.poll()})")
    except KeyboardInterrupt:
        out("stopped")
    finally:
        server.stop()
    return address


def check_bind(bind: str) -> str:
    """The address to reach servers bound to `bind` from this machine: `bind` itself, or
    the loopback for the wildcards (0.0.0.0, ::). Not an IP address: `InvalidInput`."""
    try:
        ip = ipaddress.ip_address(bind)
    except ValueError:
        raise InvalidInput(
            "--bind", f"{excerpt(bind)} is not an IP address, e.g. 127.0.0.1 or 0.0.0.0"
        ) from None
    if ip.is_unspecified:
        return "::1" if ip.version == 6 else LOOPBACK
    return str(ip)


def is_exposed(bind: str) -> bool:
    """Whether servers on `bind` can be reached from other machines."""
    return not ipaddress.ip_address(bind).is_loopback


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


@dataclass
class _Servers:
    """The running `rerun --serve-web` and the file its log goes to (a pipe left unread
    would fill and stall it)."""

    proc: subprocess.Popen[bytes]
    log: IO[bytes]

    def poll(self) -> int | None:
        return self.proc.poll()

    def last_log_line(self) -> str:
        self.log.seek(0)
        lines = self.log.read().decode(errors="replace").splitlines()
        return next((ln.strip() for ln in reversed(lines) if ln.strip()), "no message")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(SERVER_STOP_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def _start_servers(bind: str, web_port: int, grpc_port: int) -> _Servers:
    """Start `rerun --serve-web` and wait until its gRPC port takes connections."""
    exe = rerun_executable()
    if exe is None:
        raise InvalidInput("--serve", "the rerun binary is not installed; use --save FILE.rrd")
    cmd = [exe, "--serve-web", "--bind", bind, "--port", str(grpc_port)]
    cmd += ["--web-viewer-port", str(web_port)]
    env = {**os.environ, "RERUN_ANALYTICS": os.environ.get("RERUN_ANALYTICS", "off")}
    env.setdefault("TELEMETRY_ENABLED", "false")
    log = tempfile.TemporaryFile()  # noqa: SIM115 - closed by _Servers.stop
    servers = _Servers(
        subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=log, env=env), log
    )
    host = check_bind(bind)
    deadline = time.monotonic() + SERVER_START_S
    while time.monotonic() < deadline:
        if servers.poll() is not None:
            last = servers.last_log_line()
            servers.stop()
            raise InvalidInput(
                "--serve",
                f"rerun's servers did not start on {bind} ports {grpc_port}/{web_port} "
                f"({excerpt(last, 120)}); is a port in use? try --grpc-port/--web-port",
            )
        try:
            with socket.create_connection((host, grpc_port), timeout=0.5):
                return servers
        except OSError:
            time.sleep(0.1)
    servers.stop()
    raise InvalidInput("--serve", f"rerun's servers did not start in {SERVER_START_S:g} s")

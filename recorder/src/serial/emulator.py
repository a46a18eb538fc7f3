"""The firmware's host build on a pseudo-terminal, fed by the simulator's physics.

`Emulator` compiles `recorder/src/firmware` for the PC (once per source version, into the
user's cache), starts it, and plays the physical world for it (`world.World`): it reads
what the firmware reports on the child's stdout and writes sensor samples to its stdin,
20 ms ahead of the device clock. The serial rig then talks to `/dev/pts/N` exactly as
to `/dev/ttyACM0`: same bytes, same protocol code, same firmware core.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

from punctures.errors import InvalidInput, PuncturesError
from punctures.recorder.serial.world import World

FIRMWARE_DIR = Path(__file__).resolve().parent.parent / "firmware"
LOOKAHEAD_US = 20_000
FEED_PERIOD_S = 0.004


def _sources() -> list[Path]:
    src = FIRMWARE_DIR / "softbot_firmware" / "src"
    core = ["cobs.c", "crc16.c", "wire.c", "scheduler.c", "safety.c", "device.c"]
    return [src / c for c in core] + sorted((FIRMWARE_DIR / "host").glob("*.c"))


def build_host_firmware() -> Path:
    """Compile the host build (cached by a hash of its sources) and return the binary."""
    sources = _sources()
    headers = sorted((FIRMWARE_DIR / "softbot_firmware" / "src").glob("*.h")) + sorted(
        (FIRMWARE_DIR / "host").glob("*.h")
    )
    digest = hashlib.sha256()
    for path in sources + headers:
        digest.update(path.name.encode() + path.read_bytes())
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "punctures"
    binary = cache / f"softbot-firmware-host-{digest.hexdigest()[:16]}"
    if binary.exists():
        return binary
    compiler = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if compiler is None:
        raise InvalidInput("rig emulate", "no C compiler found (cc or gcc); install gcc")
    cache.mkdir(parents=True, exist_ok=True)
    tmp = binary.with_suffix(f".tmp{os.getpid()}")
    cmd = [
        compiler,
        "-std=c11",
        "-O2",
        "-Wall",
        "-Wextra",
        "-D_GNU_SOURCE",
        f"-I{FIRMWARE_DIR / 'softbot_firmware' / 'src'}",
        "-o",
        str(tmp),
        *map(str, sources),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise PuncturesError(f"firmware host build failed: {done.stderr.strip()[:2000]}")
    tmp.replace(binary)
    return binary


class Emulator:
    """A running host build and its world; `port` is the pseudo-terminal to open."""

    def __init__(self, seed: int = 0, *, capabilities: int = 3) -> None:
        self.world = World(seed=seed)
        self.notes: list[str] = []
        self._stop = threading.Event()
        binary = build_host_firmware()
        self.process = subprocess.Popen(
            [str(binary), "--caps", str(capabilities)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            bufsize=0,
        )
        assert self.process.stdout is not None
        first = self.process.stdout.readline().decode().split()
        second = self.process.stdout.readline().decode().split()
        if len(first) != 2 or first[0] != "PTY" or len(second) != 2 or second[0] != "CLOCK":
            self.process.kill()
            raise PuncturesError("the firmware host build did not start (no pseudo-terminal)")
        self.port = first[1]
        self._boot_ns = int(second[1])
        self._notes_thread = threading.Thread(
            target=self._read_notes, daemon=True, name="emulator-notes"
        )
        self._feed_thread = threading.Thread(target=self._feed, daemon=True, name="emulator-feed")
        self._notes_thread.start()
        self._feed_thread.start()

    @property
    def spec(self) -> str:
        return f"serial:{self.port}"

    def device_us(self) -> int:
        return (time.monotonic_ns() - self._boot_ns) // 1000

    def _read_notes(self) -> None:
        assert self.process.stdout is not None
        for raw in self.process.stdout:
            line = raw.decode(errors="replace").strip()
            self.notes.append(line)
            # a note the world cannot use must not stop the device
            with contextlib.suppress(ValueError, IndexError, PuncturesError):
                self.world.note(line)

    def _feed(self) -> None:
        assert self.process.stdin is not None
        while not self._stop.wait(FEED_PERIOD_S):
            data = self.world.produce(self.device_us() + LOOKAHEAD_US)
            if not data:
                continue
            try:
                self.process.stdin.write(data)
            except (BrokenPipeError, OSError, ValueError):
                return

    def valve_states(self) -> dict[int, int]:
        """Latest state of each valve index (0..13) as the host build switched it."""
        state: dict[int, int] = {}
        for line in list(self.notes):
            parts = line.split()
            if parts and parts[0] == "VALVE":
                state[int(parts[1])] = int(parts[2])
        return state

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self) -> None:
        """Stop the device (closing the pseudo-terminal: an unplugged cable)."""
        self._stop.set()
        if self.process.poll() is None:
            try:
                if self.process.stdin is not None:
                    self.process.stdin.close()
            except OSError:
                pass
            try:
                self.process.wait(timeout=2)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

"""Start-up of the command line: `punctures --help` against bare interpreters (issue 11).

Each command runs in a fresh process, `RUNS` times, interleaved so that a busy machine
slows all of them alike; the figure is each one's median wall time. Baselines, measured in
the same run: `python -c pass` (the interpreter alone) and `python -c "import typer"` (the
CLI framework, before any of our code). The installed console script is what a user runs,
so it is timed as such, and `punctures view --help` beside it (a sub-command's help loads
the same modules). Target: `punctures --help` under 0.3 s.
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

TARGET_S = 0.3
RUNS = 15


def _commands() -> dict[str, list[str]]:
    script = Path(sys.executable).with_name("punctures")
    punctures = [str(script)] if script.exists() else [shutil.which("punctures") or "punctures"]
    return {
        "python -c pass": [sys.executable, "-c", "pass"],
        'python -c "import typer"': [sys.executable, "-c", "import typer"],
        "punctures --help": [*punctures, "--help"],
        "punctures view --help": [*punctures, "view", "--help"],
    }


def _time(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, cwd=Path.home())
    return time.perf_counter() - start


def main() -> bool:
    commands = _commands()
    for argv in commands.values():  # warm the file cache and byte-code first
        _time(argv)
    times: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(RUNS):
        for name, argv in commands.items():
            times[name].append(_time(argv))
    median = {name: statistics.median(t) for name, t in times.items()}
    base = median["python -c pass"]
    typer_s = median['python -c "import typer"']
    for name, t in median.items():
        print(f"   {name:28s} {t * 1e3:6.0f} ms   x{t / base:4.1f} of python -c pass")
    ours = median["punctures --help"]
    print(
        f"   punctures --help: {ours:.3f} s, {ours - typer_s:.3f} s over importing typer "
        f"(target < {TARGET_S} s): {'ok' if ours < TARGET_S else 'ABOVE TARGET'}"
    )
    return ours < TARGET_S


if __name__ == "__main__":
    main()

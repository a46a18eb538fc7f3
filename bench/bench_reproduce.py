"""The full `punctures reproduce` (what `make reproduce` runs after installing) on this
machine: record 1,840 episodes, build four datasets, train, evaluate. Target: under
3 minutes on 2 cores. The baseline is the target itself; the stage times come from the
command's own report."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time

TARGET_S = 180.0


def main() -> bool:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = subprocess.run(
            [sys.executable, "-m", "punctures.cli.main", "reproduce", "--out", out],
            capture_output=True,
            text=True,
        )
        elapsed = time.perf_counter() - start
    if result.returncode != 0:
        print(f"   reproduce failed: {result.stderr.strip().splitlines()[-1:]}")
        return False
    stages = next(
        (line for line in result.stdout.splitlines() if line.startswith("stage times")), ""
    )
    print(
        f"   punctures reproduce: {elapsed:.0f} s (target < {TARGET_S:.0f} s): {'ok' if elapsed < TARGET_S else 'ABOVE TARGET'}"
    )
    print(f"   {stages}")
    return elapsed < TARGET_S


if __name__ == "__main__":
    main()

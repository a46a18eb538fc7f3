"""A calibration's evaluations on disk, one JSON line each, so a stopped fit resumes.

Every evaluation is a deterministic function of its point (common random numbers,
`chain`), and COBYLA's path a deterministic function of the results it is given. A fit
started again with the same settings, start profile and code therefore asks for the
same points in the same order: the history answers those it holds without running the
chain, and the fit goes on from where it stopped. The first line says which fit the
file belongs to; a file of another fit is refused rather than mixed in.

    {"history": 1, "fit": {...settings, start sha256, space keys, code version...}}
    {"point": [0.41, ...], "result": {...ChainResult...}}
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from punctures.apps.calibration.chain import ChainResult, OcsvmSetting
from punctures.errors import InvalidInput

FORMAT = 2  # 2: the one-class SVM's statistics per (nu, kernel width)
Point = tuple[float, ...]


def _result_to_json(result: ChainResult) -> dict[str, Any]:
    return {
        "statistics": result.statistics,
        "episodes": result.episodes,
        "punctured": result.punctured,
        "campaigns": result.campaigns,
        "mean_errors": list(result.mean_errors),
        "ocsvm_by_setting": [
            [setting.nu, setting.gamma_scale, stats]
            for setting, stats in result.ocsvm_by_setting.items()
        ],
    }


def _result_from_json(data: dict[str, Any]) -> ChainResult:
    working, punctured = data["mean_errors"]
    return ChainResult(
        {str(k): float(v) for k, v in data["statistics"].items()},
        int(data["episodes"]),
        int(data["punctured"]),
        (float(working), float(punctured)),
        {
            OcsvmSetting(float(nu), float(gamma)): {str(k): float(v) for k, v in s.items()}
            for nu, gamma, s in data["ocsvm_by_setting"]
        },
        int(data.get("campaigns", 1)),  # a history written before pooling: one each
    )


class History:
    """The evaluations of one fit (`fit`: what identifies it), read from and appended to
    `path` (no file: a new history)."""

    def __init__(self, path: Path, fit: dict[str, Any]) -> None:
        self.path, self.fit = path, fit
        self.known: dict[Point, ChainResult] = {}
        if path.exists():
            self._read()
        else:
            if not path.parent.is_dir():
                raise InvalidInput("--history", f"{path.parent} is not a folder")
            self._append({"history": FORMAT, "fit": fit})

    def _read(self) -> None:
        where = f"--history {self.path}"
        try:
            lines = self.path.read_text(encoding="utf-8").splitlines()
            header = json.loads(lines[0]) if lines else None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InvalidInput(
                where, f"is not a calibration history ({e}); give a new file"
            ) from None
        if not isinstance(header, dict) or header.get("history") != FORMAT:
            raise InvalidInput(where, "is not a calibration history; give a new file")
        if header.get("fit") != self.fit:
            found = header.get("fit")
            theirs: dict[str, Any] = found if isinstance(found, dict) else {}
            differ = sorted(k for k in self.fit if theirs.get(k) != self.fit[k])
            raise InvalidInput(
                where,
                f"belongs to another fit (it differs in {', '.join(differ) or 'its fields'}); "
                "give a new file",
            )
        for number, line in enumerate(lines[1:], start=2):
            try:
                entry = json.loads(line)
                point = tuple(float(x) for x in entry["point"])
                self.known[point] = _result_from_json(entry["result"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                if number != len(lines):
                    raise InvalidInput(
                        where, f"line {number} is damaged; give a new file"
                    ) from None
                # the last line, cut by a kill: dropped, and the fit runs that point again
                kept = "".join(f"{x}\n" for x in lines[:-1])
                partial = self.path.with_name(self.path.name + ".partial")
                partial.write_text(kept, encoding="utf-8")
                os.replace(partial, self.path)

    def _append(self, entry: dict[str, Any]) -> None:
        line = json.dumps(entry, allow_nan=True, sort_keys=True) + "\n"
        with self.path.open("a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())

    def get(self, point: Point) -> ChainResult | None:
        return self.known.get(point)

    def add(self, point: Point, result: ChainResult) -> None:
        if point not in self.known:
            self.known[point] = result
            self._append({"point": list(point), "result": _result_to_json(result)})

"""`datasets publish`: one dataset version as a self-contained, loadable folder.

    DIR/README.md          dataset card: Hugging Face YAML header (license, configs with
                           the splits' data files, dataset_info with the features and
                           split sizes, units), columns, counts, recipe, checksums
    DIR/data/<split>.parquet
    DIR/recipe.yaml        the recipe as built
    DIR/SHA256SUMS         `sha256sum -c` compatible

`datasets.load_dataset(DIR)` reads the card's `configs` and loads the Parquet files with
no loading script, `label` a `ClassLabel` and the windows fixed-length (the features are
in the card's `dataset_info` and in each file's `huggingface` schema metadata, since the
loader keeps none of the files' own metadata); pyarrow, pandas and DuckDB read
`data/*.parquet` directly. The splits
are verified against the catalog before they are copied and after, and the folder is
assembled under a temporary name and renamed at the end, so DIR is whole or absent.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from punctures.datasets.catalog import Catalog, DatasetEntry, sha256_file, verify_entry
from punctures.datasets.hf_features import features_of_metadata, yaml_features
from punctures.datasets.split_format import FORMAT_VERSION, UNITS
from punctures.errors import DamagedData
from punctures.validate import check_output_dir
from punctures.yamlio import dump_yaml

COLUMN_MEANINGS = {
    "episode_id": "unique within the dataset: `<campaign>/<session file stem>/<index>`",
    "campaign": "the campaign (plan) the episode was recorded in",
    "protocol": "perturbation protocol (`localisation`, `severity`)",
    "chamber": "chamber under test, from 1 at the base (1-7 on the paper's actuator)",
    "label": "class index of the chamber under test: 0 `working`, 1 `punctured` (a Hugging Face `ClassLabel`)",
    "is_punctured": '`label == "punctured"`',
    "diameter_mm": "puncture diameter of the chamber under test, 0 for none",
    "failed_chambers": "every punctured chamber in the episode's condition",
    "failed_diameters_mm": "their hole diameters, in the same order",
    "contact": "tip resting on the fixed object",
    "rig_id": "the rig the episode was recorded on",
    "rig_kind": "`sim` (simulated rig) or `serial` (hardware)",
    "repetition": "repetition index within its plan block",
    "source": "the session file the episode was read from",
    "start_ns": "rig clock at the episode's start",
    "imu_rate_hz": "declared IMU output rate",
    "n_samples": "L, IMU samples in the window (the same in every row)",
    "window_start_s": "time of the window's first sample, from the episode start",
    "dropped_samples": "IMU samples missing by sequence number, whole episode",
    "duplicated_samples": "IMU samples repeated by sequence number, whole episode",
    "max_gap_ms": "largest interval between consecutive IMU samples, whole episode",
    "flagged": "the rig flagged the episode (damaged or lost frames on a serial link)",
    "rig_quality": "the rig's account of its link during the episode (JSON), empty when none",
    "t_s": "IMU sample times in the window (L values), from the episode start",
    "imu": "the window's IMU samples, shape (6, L): rows accel_x, accel_y, accel_z (specific "
    "force, sensor frame), gyro_x, gyro_y, gyro_z (angular rate, sensor frame)",
    "valve_t_s": "valve events as the rig executed them, whole episode",
    "valve_chamber": "chamber of each valve event",
    "valve_kind": "`inlet` or `exhaust`",
    "valve_open": "true when the valve opened",
    "pressure_t_s": "pressure sample times, whole episode (null when not recorded)",
    "pressure_kpa": "gauge pressure, one inner list of every chamber per sample (null when not recorded)",
    "force_t_s": "tip-force sample times, whole episode (null when not recorded)",
    "force_n": "tip force (null when not recorded)",
}


def dataset_card(
    entry: DatasetEntry, features: dict[str, dict[str, Any]], arrow_bytes: dict[str, int]
) -> str:
    """README.md text: YAML header for the Hugging Face Hub, then the card. `features`
    are the splits' Hugging Face features (`hf_features`; {} for a format-1 split, whose
    card then has no `dataset_info`), `arrow_bytes` each split's size as Arrow data (the
    `num_bytes` Hugging Face records per split)."""
    recipe = entry.recipe
    header: dict[str, Any] = {
        "license": recipe.get("license") or "other",
        "pretty_name": f"{entry.name} {entry.version}",
        "tags": ["soft-robotics", "puncture-detection", "imu", "time-series"],
        "configs": [
            {
                "config_name": "default",
                "data_files": [
                    {"split": s.name, "path": f"data/{s.name}.parquet"} for s in entry.splits
                ],
            }
        ],
    }
    if features:
        header["dataset_info"] = {
            "features": yaml_features(features),
            "splits": [
                {"name": s.name, "num_bytes": arrow_bytes[s.name], "num_examples": s.rows}
                for s in entry.splits
            ],
        }
    header["units"] = {c: UNITS[c] for c in COLUMN_MEANINGS if c in UNITS}
    lines = ["---", dump_yaml(header).rstrip(), "---", ""]
    lines += [
        f"# {entry.name} {entry.version}",
        "",
        recipe.get("description", ""),
        "",
        "One row per episode (one perturbation of one chamber): labels, timing and quality",
        "columns, the window's IMU samples as one (6, L) array (`imu`, the same L in every",
        "row) and one list column per other signal. Split format version",
        f"{FORMAT_VERSION}. Built by softbot-punctures",
        f"(`{entry.code_version}`) on {entry.created_utc} with the recipe below.",
        "Data recorded on the simulated rig are results of the simulator, not of a real",
        "actuator (rig_kind `sim`).",
        "",
        "## Splits",
        "",
        "| split | rows | working | punctured | sha256 |",
        "| --- | --- | --- | --- | --- |",
    ]
    for s in entry.splits:
        lines.append(
            f"| {s.name} | {s.rows} | {s.classes.get('working', 0)} | "
            f"{s.classes.get('punctured', 0)} | `{s.sha256}` |"
        )
    lines += [
        "",
        "## Loading",
        "",
        "```python",
        "import datasets",
        'ds = datasets.load_dataset("path/to/this/folder").with_format("numpy")',
        'train = ds["train"][:]',
        'X, y = train["imu"], train["label"]  # (N, 6, L) as sktime and aeon take it; 0 or 1',
        "```",
        "",
        'or `pandas.read_parquet("data/train.parquet")`, or DuckDB:',
        "`SELECT label, count(*) FROM 'data/*.parquet' GROUP BY label` (`imu[1]` is",
        "accel_x). One row per IMU sample instead, for tsfresh and frame-based tools:",
        "`punctures datasets export NAME@VERSION --long --out DIR`.",
        "",
        "## Columns",
        "",
        "| column | unit | meaning |",
        "| --- | --- | --- |",
    ]
    for col, meaning in COLUMN_MEANINGS.items():
        lines.append(f"| `{col}` | {UNITS.get(col, '')} | {meaning} |")
    lines += [
        "",
        "## Recipe",
        "",
        f"sha256 of the recipe (canonical JSON): `{entry.recipe_sha256}`",
        "",
        "```yaml",
        dump_yaml(recipe).rstrip(),
        "```",
        "",
        "## Sources",
        "",
        "| file | campaign | episodes used | sha256 | rig profile (sha256) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for src in entry.sources:
        profile = f"{src.rig_profile} (`{src.rig_profile_sha256[:16]}`)" if src.rig_profile else "-"
        lines.append(
            f"| `{src.file}` | {src.campaign} | {src.episodes} | `{src.sha256}` | {profile} |"
        )
    lines += [
        "",
        f"Episodes left out while building: {entry.left_out.get('count', 0)} "
        "(listed in the catalog entry).",
        "",
        "## Checksums",
        "",
        "`SHA256SUMS` in this folder (`sha256sum -c SHA256SUMS`):",
        "",
        "```",
    ]
    lines += [f"{s.sha256}  data/{s.name}.parquet" for s in entry.splits]
    lines += ["```", ""]
    return "\n".join(lines)


def publish(catalog: Catalog, entry: DatasetEntry, out: Path) -> Path:
    """Write the published folder `out` (module docstring); returns it."""
    check_output_dir("--out", out)
    check = verify_entry(catalog, entry)
    if not check.ok:
        raise DamagedData(
            f"{entry.ref} does not match the catalog: {'; '.join(check.problems)}; "
            "nothing was published (rebuild or restore the files first)"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.publish-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    first = entry.splits[0].name
    try:
        (tmp / "data").mkdir(parents=True)
        for s in entry.splits:
            dst = tmp / "data" / f"{s.name}.parquet"
            shutil.copyfile(catalog.split_path(entry, s), dst)
            if sha256_file(dst) != s.sha256:
                raise DamagedData(f"{s.path} changed while it was copied; publish again")
        features = features_of_metadata(pq.read_schema(tmp / "data" / f"{first}.parquet").metadata)
        arrow_bytes = {
            s.name: pq.read_table(tmp / "data" / f"{s.name}.parquet").nbytes for s in entry.splits
        }
        (tmp / "README.md").write_text(dataset_card(entry, features, arrow_bytes), encoding="utf-8")
        (tmp / "recipe.yaml").write_text(dump_yaml(entry.recipe), encoding="utf-8")
        (tmp / "SHA256SUMS").write_text(
            "".join(f"{s.sha256}  data/{s.name}.parquet\n" for s in entry.splits), encoding="utf-8"
        )
        (tmp / "catalog-entry.json").write_text(
            json.dumps(entry.to_dict(), indent=2, sort_keys=True) + "\n", encoding="utf-8"
        )
        if out.exists():
            out.rmdir()
        os.rename(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out

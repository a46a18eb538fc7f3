"""`punctures datasets ...`: build, list, show, verify, publish, export and import datasets.

Every command takes `--catalog FILE` (default: catalog.yaml in the current folder, else
the repository's) and reports with `--json` on stdout; progress and reports for people
go to stderr. Exit codes: 0 success, 1 damaged data or a failed check, 2 bad input.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from punctures.cli.options import (
    CLUSTER_OPTION,
    SCHEDULER_FILE_OPTION,
    cluster_spec,
    echo_json,
)
from punctures.errors import EXIT_DAMAGED, InvalidInput

app = typer.Typer(
    help="Turn recordings into versioned Parquet datasets, check and publish them.",
    no_args_is_help=True,
)

CATALOG = typer.Option(
    None,
    "--catalog",
    help="The catalog file (default: catalog.yaml here, else the repository's).",
)
JSON = typer.Option(False, "--json", help="Print a machine-readable result on stdout.")


def _catalog_path(value: Path | None) -> Path:
    from punctures.datasets.catalog import default_catalog_path

    return value if value is not None else default_catalog_path()


@app.command()
def build(
    recipe: str = typer.Argument(
        ..., help="Built-in recipe (dataset1, dataset2, dataset3, severity) or a YAML file."
    ),
    sources: list[Path] = typer.Option(..., "--from", help="Folder of recordings (repeatable)."),
    version: str = typer.Option(..., "--version", help="Semantic version X.Y.Z of this build."),
    name: str = typer.Option(None, "--name", help="Dataset name (default: the recipe's)."),
    catalog: Path = CATALOG,
    workers: int | None = typer.Option(
        None,
        "--workers",
        help="Read the recordings on a local Dask cluster of N workers (default: this process).",
    ),
    cluster: str | None = CLUSTER_OPTION,
    scheduler_file: Path | None = SCHEDULER_FILE_OPTION,
    duplicates: str = typer.Option(
        "refuse",
        "--duplicates",
        help="An episode complete in two files of a campaign: refuse (default), or keep the "
        "copy in the first or the last file.",
    ),
    json: bool = JSON,
) -> None:
    """Build a dataset version from recordings and register it in the catalog.

    The same bytes whatever reads the files: this process, --workers N, or a cluster."""
    from punctures.cluster import open_engine
    from punctures.datasets.build import build_dataset
    from punctures.datasets.build_files import Duplicates
    from punctures.datasets.recipes import load_recipe
    from punctures.errors import InvalidInput
    from punctures.progress import open_progress

    try:
        keep = Duplicates(duplicates)
    except ValueError:
        choices = ", ".join(d.value for d in Duplicates)
        raise InvalidInput("--duplicates", f"{duplicates!r}: expected one of {choices}") from None

    if workers is None and cluster is None and scheduler_file is None:
        workers = 1  # a build reads in this process unless told otherwise
    spec = cluster_spec(workers, cluster, scheduler_file)
    r = load_recipe(recipe)
    with open_progress() as shown, open_engine(spec, shown) as engine:
        result = build_dataset(
            r,
            list(sources),
            version,
            _catalog_path(catalog),
            name=name,
            progress=shown,
            engine=engine,
            duplicates=keep,
        )
    for lo in result.left_out[:20]:
        typer.echo(f"left out {lo.episode_id}: {lo.reason}", err=True)
    if len(result.left_out) > 20:
        typer.echo(f"... and {len(result.left_out) - 20} more episodes left out", err=True)
    for f in result.report.files:
        for p in f.problems:
            typer.echo(f"{f.file}: {p}", err=True)
    if json:
        echo_json(result.to_dict())
        return
    e = result.entry
    what = "built" if result.status == "created" else "already in the catalog, identical:"
    typer.echo(f"{what} {e.ref}: {e.rows} episodes in {result.seconds:.1f} s")
    for restored in result.restored:
        typer.echo(f"  restored {restored} from the same bytes rebuilt")
    for s in e.splits:
        classes = ", ".join(f"{v} {k}" for k, v in s.classes.items())
        typer.echo(f"  {s.name}: {s.rows} rows ({classes}) {s.path}")


@app.command(name="list")
def list_(catalog: Path = CATALOG, json: bool = JSON) -> None:
    """List every dataset version in the catalog."""
    from punctures.datasets.catalog import load_catalog

    # a catalog named with --catalog must exist; the default one may not have been made yet
    cat = load_catalog(_catalog_path(catalog), must_exist=catalog is not None)
    rows: list[dict[str, Any]] = [
        {
            "dataset": e.ref,
            "rows": e.rows,
            "splits": {s.name: s.rows for s in e.splits},
            "created_utc": e.created_utc,
        }
        for e in cat.entries
    ]
    if json:
        echo_json(rows)
        return
    if not rows:
        typer.echo(f"no datasets in {cat.path}")
    for r in rows:
        splits = ", ".join(f"{k} {v}" for k, v in r["splits"].items())
        typer.echo(f"{r['dataset']:<24} {r['rows']:>6} episodes ({splits})  {r['created_utc']}")


@app.command()
def show(
    ref: str = typer.Argument(..., metavar="NAME@VERSION"),
    catalog: Path = CATALOG,
    json: bool = JSON,
) -> None:
    """Show one version: recipe, sources, splits with counts and checksums."""
    from punctures.datasets.catalog import load_catalog
    from punctures.yamlio import dump_yaml

    cat = load_catalog(_catalog_path(catalog))
    entry = cat.get(ref)
    if json:
        echo_json(entry.to_dict())
        return
    typer.echo(dump_yaml(entry.to_dict()).rstrip())


@app.command()
def verify(
    ref: str = typer.Argument(None, metavar="[NAME@VERSION]", help="One version (default: all)."),
    catalog: Path = CATALOG,
    sources: Path = typer.Option(
        None,
        "--sources",
        help="Also re-hash the source recordings, found in this folder of campaign folders.",
    ),
    json: bool = JSON,
) -> None:
    """Re-hash the split files; name every file that changed or went missing (exit 1)."""
    from punctures.datasets.catalog import load_catalog, verify_entry

    if sources is not None and not sources.is_dir():
        raise InvalidInput("--sources", f"{sources} is not a folder; give the recordings' folder")
    cat = load_catalog(_catalog_path(catalog))
    entries = [cat.get(ref)] if ref else cat.entries
    results = [verify_entry(cat, e, sources) for e in entries]
    if json:
        echo_json({"ok": all(r.ok for r in results), "datasets": [r.to_dict() for r in results]})
    else:
        if not results:
            typer.echo(f"no datasets in {cat.path}")
        for r in results:
            if r.ok:
                typer.echo(f"ok {r.ref}")
            for p in r.problems:
                typer.echo(f"error: {r.ref}: {p}", err=True)
    if not all(r.ok for r in results):
        bad = [r.ref for r in results if not r.ok]
        if not json:
            typer.echo(
                f"error: {len(bad)} dataset version(s) do not match {cat.path.name}: "
                f"{', '.join(bad)}; restore the files or rebuild under a new version",
                err=True,
            )
        raise typer.Exit(EXIT_DAMAGED)


@app.command()
def publish(
    ref: str = typer.Argument(..., metavar="NAME@VERSION"),
    out: Path = typer.Option(..., "--out", help="New folder to write."),
    catalog: Path = CATALOG,
    json: bool = JSON,
) -> None:
    """Write a self-contained folder with the splits and a Hugging Face dataset card."""
    from punctures.datasets.catalog import load_catalog
    from punctures.datasets.publish import publish as do_publish

    cat = load_catalog(_catalog_path(catalog))
    entry = cat.get(ref)
    folder = do_publish(cat, entry, out)
    if json:
        echo_json(
            {
                "dataset": entry.ref,
                "out": str(folder),
                "splits": {s.name: s.rows for s in entry.splits},
            }
        )
        return
    typer.echo(f"published {entry.ref} to {folder}")


@app.command()
def export(
    ref: str = typer.Argument(..., metavar="NAME@VERSION"),
    out: Path = typer.Option(..., "--out", help="New folder to write."),
    long: bool = typer.Option(
        False,
        "--long",
        help="One row per IMU sample (tsfresh, frame-based tools): "
        "<split>.samples.parquet and <split>.episodes.parquet.",
    ),
    split: list[str] = typer.Option(
        None, "--split", help="Split to export (repeat; default: every split)."
    ),
    catalog: Path = CATALOG,
    json: bool = JSON,
) -> None:
    """Write a dataset version in another layout than its splits' (one row per episode)."""
    from punctures.datasets.catalog import load_catalog
    from punctures.datasets.export_long import export_long

    if not long:
        raise InvalidInput(
            "--long",
            "choose the layout to export: --long (one row per IMU sample); the one row per "
            "episode layout is the splits themselves (`punctures datasets publish`)",
        )
    cat = load_catalog(_catalog_path(catalog))
    entry = cat.get(ref)
    done = export_long(cat, entry, out, split or None)
    if json:
        echo_json({"dataset": entry.ref, "out": str(out), "splits": [d.to_dict() for d in done]})
        return
    for d in done:
        typer.echo(f"{entry.ref}:{d.name}: {d.episodes} episodes, {d.samples} samples")
    typer.echo(f"exported {entry.ref} (one row per IMU sample) to {out}")


@app.command(name="import-csv")
def import_csv(
    mapping: Path = typer.Argument(..., metavar="MAPPING.yaml"),
    out: Path = typer.Option(..., "--out", help="New campaign folder to write (MCAP)."),
    catalog: Path = CATALOG,
    json: bool = JSON,
) -> None:
    """Convert CSV files recorded elsewhere into a campaign folder of MCAP recordings."""
    from punctures.datasets.csv_import import import_csv as do_import
    from punctures.datasets.csv_mapping import load_mapping

    del catalog  # accepted like every datasets command; importing does not touch it
    result = do_import(load_mapping(mapping), out)
    if json:
        echo_json(result.to_dict())
        return
    typer.echo(
        f"imported {result.episodes} episodes from {result.files} CSV files into {result.out}"
    )

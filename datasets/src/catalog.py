"""catalog.yaml: every dataset version built, what it was built from, and its checksums.

Model (typed, validated on load so a hand-edited or tampered catalog is refused with the
entry and field named):

    format: punctures-catalog/1
    datasets:
      - name: dataset1
        version: 1.0.0
        created_utc: '2026-01-01T12:00:00Z'
        code_version: softbot-punctures 0.1.0 (git 1a2b3c4d)
        recipe_sha256: ...
        recipe: {...every field, defaults filled in...}
        sources: [{file, sha256, bytes, campaign, campaign_id, episodes,
                   rig_profile, rig_profile_sha256}]
        left_out: {count: 0, episodes: [{episode_id, source, reason}]}
        splits: [{name, path, rows, bytes, sha256, classes: {working: n, punctured: n}}]

Rules: a version is immutable (same name and version, other content: refused); split
paths are relative to the catalog's folder, and no path may leave it (no absolute path,
no `..`, no symlink pointing out). Writing is atomic (temporary file, fsync, rename)
under an exclusive lock, and always the last step of a build, so a failed build leaves
the catalog as it was.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import subprocess
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import punctures
from punctures import __version__
from punctures.errors import DamagedData, InvalidInput
from punctures.locks import exclusive
from punctures.validate import path_inside
from punctures.yamlio import dump_yaml, load_yaml

if TYPE_CHECKING:
    from punctures.datasets.split_format import SplitColumns

FORMAT = "punctures-catalog/1"
VERSION_RE = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)$")
HEADER = (
    "# The dataset catalog: every dataset version built here, with its recipe, sources\n"
    "# and checksums (docs/datasets.md). Written by `punctures datasets build`; do not\n"
    "# edit by hand.\n"
)
LEFT_OUT_LISTED = 200  # left-out episodes named in the catalog; the count is always exact


@dataclass(frozen=True)
class SourceFile:
    file: str  # <campaign folder>/<session file> (shown, never opened)
    sha256: str
    bytes: int
    campaign: str
    campaign_id: str
    episodes: int  # episodes of this file in the dataset
    # The simulated rig's profile the file was recorded on, and the sha256 of the profile
    # file (docs/simulator.md, "Rig profiles"); empty for a real rig and older catalogs.
    rig_profile: str = ""
    rig_profile_sha256: str = ""


@dataclass(frozen=True)
class SplitEntry:
    name: str
    path: str  # relative to the catalog's folder, POSIX separators
    rows: int
    bytes: int
    sha256: str
    classes: dict[str, int]


@dataclass(frozen=True)
class DatasetEntry:
    name: str
    version: str
    created_utc: str
    code_version: str
    recipe_sha256: str
    recipe: dict[str, Any]
    sources: tuple[SourceFile, ...]
    splits: tuple[SplitEntry, ...]
    left_out: dict[str, Any] = field(default_factory=lambda: {"count": 0, "episodes": []})

    @property
    def ref(self) -> str:
        return f"{self.name}@{self.version}"

    @property
    def rows(self) -> int:
        return sum(s.rows for s in self.splits)

    def content(self) -> dict[str, Any]:
        """What must be equal for two builds to be 'the same version'."""
        return {
            "recipe_sha256": self.recipe_sha256,
            "sources": sorted((s.sha256, s.episodes) for s in self.sources),
            "splits": [(s.name, s.rows, s.sha256) for s in self.splits],
        }

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["sources"] = [asdict(s) for s in self.sources]
        d["splits"] = [asdict(s) for s in self.splits]
        return d


def check_version(version: str) -> str:
    if not isinstance(version, str) or not VERSION_RE.fullmatch(version):
        raise InvalidInput("--version", f"{version!r} is not a semantic version X.Y.Z, e.g. 1.0.0")
    return version


def parse_ref(ref: str) -> tuple[str, str]:
    """NAME@VERSION, both checked."""
    from punctures.datasets.recipes import check_name

    name, sep, version = ref.partition("@")
    if not sep:
        raise InvalidInput("NAME@VERSION", f"{ref!r} has no @VERSION, e.g. dataset1@1.0.0")
    check_name("NAME@VERSION", name)
    if not VERSION_RE.fullmatch(version):
        raise InvalidInput("NAME@VERSION", f"{version!r} is not a version X.Y.Z in {ref!r}")
    return name, version


def safe_path(root: Path, rel: str, where: str) -> Path:
    """`root / rel`, refusing any path that could leave `root`."""
    return path_inside(
        root, rel, where, "catalog folder", "restore catalog.yaml from version control"
    )


def _entry(data: Any, where: str, root: Path) -> DatasetEntry:
    def need(d: Any, key: str, kind: type | tuple[type, ...], at: str) -> Any:
        if not isinstance(d, dict) or key not in d or not isinstance(d[key], kind):
            raise DamagedData(f"{at}.{key}: missing or of the wrong type; the catalog is damaged")
        return d[key]

    try:
        sources = tuple(
            SourceFile(
                **{k: need(s, k, t, f"{where}.sources[{i}]") for k, t in _SOURCE_TYPES},
                **{
                    k: need(s, k, str, f"{where}.sources[{i}]")
                    for k in _SOURCE_OPTIONAL
                    if isinstance(s, dict) and k in s
                },
            )
            for i, s in enumerate(need(data, "sources", list, where))
        )
        splits = []
        for i, s in enumerate(need(data, "splits", list, where)):
            at = f"{where}.splits[{i}]"
            split = SplitEntry(**{k: need(s, k, t, at) for k, t in _SPLIT_TYPES})
            safe_path(root, split.path, f"{at}.path")
            splits.append(split)
        entry = DatasetEntry(
            name=need(data, "name", str, where),
            version=str(need(data, "version", str, where)),
            created_utc=str(need(data, "created_utc", str, where)),
            code_version=str(need(data, "code_version", str, where)),
            recipe_sha256=need(data, "recipe_sha256", str, where),
            recipe=need(data, "recipe", dict, where),
            sources=sources,
            splits=tuple(splits),
            left_out=data.get("left_out") or {"count": 0, "episodes": []},
        )
    except TypeError as err:
        raise DamagedData(f"{where}: {err}; the catalog is damaged") from None
    if not VERSION_RE.fullmatch(entry.version):
        raise DamagedData(f"{where}.version: {entry.version!r} is not X.Y.Z")
    return entry


_SOURCE_TYPES = (
    ("file", str),
    ("sha256", str),
    ("bytes", int),
    ("campaign", str),
    ("campaign_id", str),
    ("episodes", int),
)
_SOURCE_OPTIONAL = ("rig_profile", "rig_profile_sha256")  # absent in catalogs built before
_SPLIT_TYPES = (
    ("name", str),
    ("path", str),
    ("rows", int),
    ("bytes", int),
    ("sha256", str),
    ("classes", dict),
)


@dataclass
class Catalog:
    path: Path
    entries: list[DatasetEntry]

    @property
    def root(self) -> Path:
        return self.path.parent

    def find(self, name: str, version: str) -> DatasetEntry | None:
        for e in self.entries:
            if e.name == name and e.version == version:
                return e
        return None

    def get(self, ref: str) -> DatasetEntry:
        name, version = parse_ref(ref)
        entry = self.find(name, version)
        if entry is None:
            have = sorted(e.version for e in self.entries if e.name == name)
            hint = (
                f"versions of {name}: {', '.join(have)}"
                if have
                else "see `punctures datasets list`"
            )
            raise InvalidInput(ref, f"no such dataset version in {self.path}; {hint}")
        return entry

    def split_path(self, entry: DatasetEntry, split: SplitEntry) -> Path:
        return safe_path(self.root, split.path, f"{entry.ref} split {split.name}")

    def to_yaml(self) -> str:
        return HEADER + dump_yaml(
            {"format": FORMAT, "datasets": [e.to_dict() for e in self.entries]}
        )


def load_catalog(path: Path, *, must_exist: bool = True) -> Catalog:
    """Read and validate a catalog; a missing file is an empty catalog unless required."""
    if not path.exists():
        if must_exist:
            raise InvalidInput(
                str(path), "no catalog here; build a dataset first or pass --catalog FILE"
            )
        return Catalog(path, [])
    data = load_yaml(path)
    if data is None:
        data = {"datasets": []}
    if not isinstance(data, dict) or not isinstance(data.get("datasets", []), list):
        raise DamagedData(f"{path}: not a dataset catalog (expected a `datasets:` list)")
    if data.get("format", FORMAT) != FORMAT:
        raise DamagedData(f"{path}: catalog format {data.get('format')!r}, expected {FORMAT}")
    entries = [
        _entry(d, f"{path.name}: datasets[{i}]", path.parent)
        for i, d in enumerate(data.get("datasets") or [])
    ]
    seen: set[str] = set()
    for e in entries:
        if e.ref in seen:
            raise DamagedData(f"{path}: {e.ref} is listed twice; the catalog is damaged")
        seen.add(e.ref)
    return Catalog(path, entries)


@contextlib.contextmanager
def locked(path: Path) -> Iterator[None]:
    """An exclusive lock beside the catalog, held while it is read, checked and written
    (a second build waits for it; `punctures.locks`)."""
    with exclusive(path.with_name(path.name + ".lock"), wait=True):
        yield


def write_atomic(path: Path, data: bytes) -> None:
    """Write a file so that readers see the old or the new content, never a mixture."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    with contextlib.suppress(OSError):
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def save_catalog(catalog: Catalog) -> None:
    write_atomic(catalog.path, catalog.to_yaml().encode("utf-8"))


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def _checkout_root() -> Path:
    """The folder holding the `punctures/` package: a source checkout's root when run from
    one (the installed files link back to it), else an installation's site-packages."""
    return Path(punctures.__file__).resolve().parent.parent


def code_version() -> str:
    """The package version, plus the git commit when run from a checkout."""
    text = f"softbot-punctures {__version__}"
    repo = _checkout_root()
    if (repo / ".git").exists():
        try:
            out = subprocess.run(
                ["git", "-C", str(repo), "describe", "--always", "--dirty", "--abbrev=12"],
                capture_output=True,
                text=True,
                timeout=5,
                check=False,
            )
            if out.returncode == 0 and out.stdout.strip():
                text += f" (git {out.stdout.strip()})"
        except (OSError, subprocess.SubprocessError):
            pass
    return text


@dataclass
class VerifyResult:
    ref: str
    ok: bool
    problems: list[str]

    def to_dict(self) -> dict[str, Any]:
        return {"dataset": self.ref, "ok": self.ok, "problems": self.problems}


def _source_problems(entry: DatasetEntry, sources: Path) -> list[str]:
    """Each source recording of `entry` missing under `sources` or changed (sha256)."""
    problems: list[str] = []
    for src in entry.sources:
        campaign_dir, _, session = src.file.rpartition("/")
        candidates = [sources / src.file]
        if sources.name == campaign_dir:
            candidates.append(sources / session)
        path = next((c for c in candidates if c.is_file()), None)
        if path is None:
            problems.append(f"source {src.file} is missing under {sources}")
        elif sha256_file(path) != src.sha256:
            problems.append(f"source {path} changed since the build (sha256 differs)")
    return problems


def verify_entry(
    catalog: Catalog, entry: DatasetEntry, sources: Path | None = None
) -> VerifyResult:
    """Re-hash every split of a version; name each file that changed or went missing.

    With `sources`, also re-hash the recordings the version was built from, found as
    `sources/<campaign folder>/<session file>` (or inside `sources` itself when it is that
    campaign folder): the check that the recordings at hand are the ones it came from."""
    problems = [] if sources is None else _source_problems(entry, sources)
    for split in entry.splits:
        split_file = catalog.split_path(entry, split)
        shown = split.path
        if not split_file.is_file():
            problems.append(f"{shown} is missing (split {split.name})")
            continue
        size = split_file.stat().st_size
        digest = sha256_file(split_file)
        if digest != split.sha256:
            problems.append(
                f"{shown} changed: sha256 {digest[:16]}..., catalog says {split.sha256[:16]}... "
                f"({size} bytes, catalog says {split.bytes})"
            )
    return VerifyResult(entry.ref, not problems, problems)


def parse_split_ref(ref: str, default_split: str = "test") -> tuple[str, str]:
    """`dataset1@1.0.0:train` -> ("dataset1@1.0.0", "train"); the split defaults to test."""
    dataset, sep, split = ref.partition(":")
    return dataset, (split if sep else default_split)


def verified_split_path(
    ref: str, catalog_path: Path | None = None, default_split: str = "test"
) -> tuple[Path, DatasetEntry, str]:
    """(file, entry, split name) of one split of a catalogued version, refusing a file
    that is missing or whose bytes changed since the build (sha256)."""
    dataset, split = parse_split_ref(ref, default_split)
    catalog = load_catalog(catalog_path or default_catalog_path())
    entry = catalog.get(dataset)
    chosen = next((s for s in entry.splits if s.name == split), None)
    if chosen is None:
        have = ", ".join(s.name for s in entry.splits)
        raise InvalidInput(ref, f"{dataset} has no split {split!r}; it has {have}")
    path = catalog.split_path(entry, chosen)
    if not path.exists():
        raise DamagedData(f"{path}: split file missing; run `punctures datasets verify {dataset}`")
    if sha256_file(path) != chosen.sha256:
        raise DamagedData(
            f"{path}: changed since it was built (sha256 differs); run `punctures datasets verify {dataset}`"
        )
    return path, entry, split


def open_split(
    ref: str, catalog_path: Path | None = None, default_split: str = "test"
) -> tuple[SplitColumns, DatasetEntry]:
    """Read one split of a catalogued dataset version (`NAME@VERSION[:split]`), its sha256
    checked first; the columns are named `NAME@VERSION:split`."""
    from punctures.datasets.split_format import read_split  # pyarrow, only when reading

    path, entry, split = verified_split_path(ref, catalog_path, default_split)
    return read_split(path, name=f"{entry.ref}:{split}"), entry


def default_catalog_path() -> Path:
    """catalog.yaml in the current folder, else the repository's (a source checkout)."""
    here = Path.cwd() / "catalog.yaml"
    if here.exists():
        return here
    repo = _checkout_root() / "catalog.yaml"
    if repo.exists():
        return repo
    return here

"""`make mutation`: cosmic-ray over the modules of .ci/mutation/config.toml, one at a time.

    python .ci/mutation/run.py [MODULE ...] [--minutes N] [--sample N [--seed S]] [--report-only]

Why a copy: cosmic-ray writes each mutant into the file it tests. Here it does so in a
scratch copy of the tree (runs/mutation/tree, refreshed on every start, imported through
PYTHONPATH ahead of the editable install), so the working files are never left mutated,
whatever stops a run. Sessions (runs/mutation/<module>.sqlite) keep every result: a run
stopped by `--minutes` or Ctrl-C resumes where it stopped; a session whose module source
changed since is started afresh, since its mutants point into the old text.

The report per module: killed, timeout (also a kill: the tests never finished),
incompetent (the mutant cannot even be applied, imported or compiled: not counted),
survived, equivalent
(survivors listed in config.toml with the reason no input can tell them from the
original) and not yet run; the score is the share of non-equivalent mutants killed.
Exit 1 when a module that ran to the end scores below `target`.

`--sample N` runs only a seeded random sample of N of each module's mutants (the same N
for the same seed and source: the mutants are put in their source order and shuffled by
the seed), for modules too big to run whole in the time at hand; the report then counts
the mutants out of the sample as not run and says the sample's size.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CONFIG = Path(__file__).with_name("config.toml")
sys.path.insert(0, str(CONFIG.parent))  # c_mutants.py beside this file
RUNS = ROOT / "runs" / "mutation"
TREE = RUNS / "tree"
BIN = Path(sys.executable).parent
# never copied into the scratch tree: environments, results, caches, git's own files
SKIP = {".venv", "runs", ".git", "build", ".pytest_cache", ".ruff_cache", ".mypy_cache"}


def copy_tree() -> None:
    """The working tree (edits included, so mutants test what is on disk) into TREE."""
    if TREE.exists():
        shutil.rmtree(TREE)
    TREE.mkdir(parents=True)
    for entry in ROOT.iterdir():
        if entry.name in SKIP or entry.name.endswith(".egg-info"):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.copytree(
                entry,
                TREE / entry.name,
                symlinks=True,
                ignore=shutil.ignore_patterns("__pycache__"),
            )
        else:
            shutil.copy2(entry, TREE / entry.name, follow_symlinks=False)


def tests_command(module: dict) -> str:
    return " ".join(pytest_command(module))


def cosmic_config(name: str, module: dict, cfg: dict) -> Path:
    command = tests_command(module)
    text = (
        "[cosmic-ray]\n"
        f"module-path = {json.dumps(module['path'])}\n"
        f"timeout = {float(cfg['timeout'])}\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(command)}\n"
        '\n[cosmic-ray.distributor]\nname = "local"\n'
        "\n[cosmic-ray.filters.operators-filter]\n"
        f"exclude-operators = {json.dumps(cfg['exclude-operators'])}\n"
    )
    path = RUNS / f"{name}.toml"
    path.write_text(text)
    return path


def environment() -> dict[str, str]:
    """Imports from the scratch tree; the firmware builds of mutants in a cache of their
    own (runs/mutation/cache), never the user's."""
    return {**os.environ, "PYTHONPATH": str(TREE), "XDG_CACHE_HOME": str(RUNS / "cache")}


def run(args: list[str], **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=TREE, env=environment(), text=True, capture_output=True, **kw)


def prepare(name: str, module: dict, cfg: dict, renew: bool = True) -> tuple[Path, Path]:
    """The session of `name`, initialised (and filtered) unless it holds this source's;
    without `renew` (a report) a session of an older source is kept, and said so."""
    toml_path = cosmic_config(name, module, cfg)
    session = RUNS / f"{name}.sqlite"
    stamp = RUNS / f"{name}.source-sha256"
    digest = hashlib.sha256((ROOT / module["path"]).read_bytes()).hexdigest()
    stale = stamp.exists() and stamp.read_text() != digest
    if session.exists() and stale and not renew:
        print(f"{name}: these results are of an older {module['path']}", flush=True)
    elif not session.exists() or not stamp.exists() or stale:
        session.unlink(missing_ok=True)
        for step in (
            [str(BIN / "cosmic-ray"), "init", str(toml_path), str(session)],
            [str(BIN / "cr-filter-operators"), str(session), str(toml_path)],
        ):
            done = run(step)
            if done.returncode != 0:
                sys.exit(f"error: {' '.join(step)} failed:\n{done.stderr[-2000:]}")
        stamp.write_text(digest)
    return toml_path, session


def pytest_command(module: dict) -> list[str]:
    """The module's fast tests, stopping at the first failure (a mutant killed)."""
    return [
        str(BIN / "python"),
        "-m",
        "pytest",
        "-x",
        "-q",
        "-p",
        "no:cacheprovider",
        *module["tests"],
    ]


def baseline(name: str, module: dict) -> None:
    """The module's tests must pass unmutated, or every mutant would count as killed."""
    done = run(pytest_command(module))
    if done.returncode != 0:
        sys.exit(f"error: {name}: the tests fail without a mutant:\n{done.stdout[-3000:]}")


def _run_until(command: list[str], deadline: float) -> bool:
    """Run `command` at the lowest priority until it ends or `deadline` (monotonic); True
    when it ended. On the deadline its whole process group is stopped."""
    proc = subprocess.Popen(
        ["nice", "-n", "19", *command],
        cwd=TREE,
        env=environment(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        proc.wait(timeout=max(1.0, deadline - time.monotonic()))
        return True
    except subprocess.TimeoutExpired:
        return False
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait()


def execute(toml_path: Path, session: Path, deadline: float) -> bool:
    """Run the pending mutants until done or `deadline` (monotonic); True when done."""
    return _run_until([str(BIN / "cosmic-ray"), "exec", str(toml_path), str(session)], deadline)


def sample_ids(session: Path, n: int, seed: int) -> list[str]:
    """The job ids of a seeded sample of `n` of the session's mutants (operators left out
    not counted), in the order they run: put in source order, then shuffled by `seed`."""
    dump = run([str(BIN / "cosmic-ray"), "dump", str(session)])
    items = []
    for line in dump.stdout.splitlines():
        item, result = json.loads(line)
        if result is not None and result["worker_outcome"] == "skipped":
            continue
        (m,) = item["mutations"]
        key = (tuple(m["start_pos"]), tuple(m["end_pos"]), m["operator_name"], m["occurrence"])
        items.append((key, item["job_id"]))
    items.sort()
    ids = [job_id for _, job_id in items]
    random.Random(seed).shuffle(ids)
    return ids[:n]


def execute_sample(module: dict, cfg: dict, session: Path, ids: list[str], deadline: float) -> bool:
    """Run the mutants `ids` not run yet, in order, until done or `deadline`; True when
    done. Each result is stored as it comes (retest.py), so a stopped run resumes."""
    dump = run([str(BIN / "cosmic-ray"), "dump", str(session)])
    done = {json.loads(ln)[0]["job_id"] for ln in dump.stdout.splitlines() if json.loads(ln)[1]}
    todo = [i for i in ids if i not in done]
    if not todo:
        return True
    script = str(Path(__file__).with_name("retest.py"))
    command = [str(BIN / "python"), script, str(session), tests_command(module)]
    return _run_until([*command, str(cfg["timeout"]), *todo], deadline)


@dataclass
class Tally:
    killed: int = 0
    timeout: int = 0
    incompetent: int = 0
    survived: list[str] = field(default_factory=list)
    equivalent: list[str] = field(default_factory=list)
    pending: int = 0
    skipped: int = 0
    sample: int = 0  # the size of the seeded sample run (0: every mutant)

    @property
    def score(self) -> float | None:
        kills = self.killed + self.timeout
        total = kills + len(self.survived)
        return kills / total if total else None


def equivalents(name: str, cfg: dict) -> dict[tuple[str, str, int], str]:
    """(operator, source line, which occurrence of that line) -> reason, of `name`."""
    return {
        (e["operator"], e["line"].strip(), e.get("occurrence", 1)): e["reason"]
        for e in cfg.get("equivalent", [])
        if e["module"] == name and "line" in e
    }


ANNOTATION = (
    "in a function's annotation: a string under `from __future__ import annotations`, "
    "never evaluated (nothing here calls get_type_hints)"
)


def annotation_spans(source: str) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """The (start, end) positions (line, column) of every function signature annotation
    of a module that defers annotations; empty when it does not. A mutant inside one
    cannot change behaviour, so a surviving one is equivalent."""
    import ast

    tree = ast.parse(source)
    if "from __future__ import annotations" not in source:
        return []
    spans = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            a = node.args
            args = [*a.posonlyargs, *a.args, *a.kwonlyargs, a.vararg, a.kwarg]
            notes = [x.annotation for x in args if x is not None] + [node.returns]
            spans += [
                ((n.lineno, n.col_offset), (n.end_lineno or n.lineno, n.end_col_offset or 0))
                for n in notes
                if n is not None
            ]
    return spans


def mutated_line(diff: str) -> str:
    """The mutant's changed line, from cosmic-ray's diff (for equivalents that name it,
    where one source line holds several mutants of the same operator)."""
    plus = [
        ln[1:].strip()
        for ln in diff.splitlines()
        if ln.startswith("+") and not ln.startswith("+++")
    ]
    return plus[0] if plus else ""


def nth(text: str, row: int) -> int:
    """Which occurrence of its text line `row` (1-based) is, counting from the top."""
    lines = [ln.strip() for ln in text.split("\n")]
    return lines[:row].count(lines[row - 1])


def tally(
    name: str, module: dict, session: Path, cfg: dict, sample: list[str] | None = None
) -> Tally:
    dump = run([str(BIN / "cosmic-ray"), "dump", str(session)])
    original = (ROOT / module["path"]).read_text()
    source = original.splitlines()
    known = equivalents(name, cfg)
    by_mutant = {
        e["mutant"].strip(): e["reason"]
        for e in cfg.get("equivalent", [])
        if e["module"] == name and "mutant" in e
    }
    notes = annotation_spans(original)
    out = Tally(sample=len(sample) if sample is not None else 0)
    chosen = set(sample) if sample is not None else None
    for line in dump.stdout.splitlines():
        item, result = json.loads(line)
        (mutation,) = item["mutations"]
        if chosen is not None and item["job_id"] not in chosen:
            # outside the sample: not run (whatever an earlier run of it gave)
            skipped = result is not None and result["worker_outcome"] == "skipped"
            out.skipped += skipped
            out.pending += not skipped
            continue
        row = mutation["start_pos"][0]
        text = source[row - 1].strip() if row <= len(source) else ""
        where = f"{module['path']}:{row} {mutation['operator_name']} | {text}"
        if result is None:
            out.pending += 1
        elif result["worker_outcome"] == "skipped":
            out.skipped += 1
        elif result["test_outcome"] == "survived":
            reason = known.get((mutation["operator_name"], text, nth(original, row)))
            reason = reason or by_mutant.get(mutated_line(result.get("diff") or ""))
            start = tuple(mutation["start_pos"])
            if reason is None and any(a <= start < b for a, b in notes):
                reason = ANNOTATION
            if reason is None:
                out.survived.append(where)
            else:
                out.equivalent.append(f"{where}  [{reason}]")
        elif result["test_outcome"] == "incompetent":
            out.incompetent += 1
        elif (result.get("output") or "").strip() == "timeout":
            out.timeout += 1
        else:
            out.killed += 1
    return out


def run_c(
    name: str, module: dict, cfg: dict, deadline: float, execute_now: bool
) -> tuple[Tally, bool]:
    """The C mutants of `module` (c_mutants.py), one after the other, each compiled by
    the tests' own host build; results kept in runs/mutation/<name>.json."""
    from c_mutants import mutants

    path = TREE / module["path"]
    original = (ROOT / module["path"]).read_text()
    digest = hashlib.sha256(original.encode()).hexdigest()
    store = RUNS / f"{name}.json"
    saved = json.loads(store.read_text()) if store.exists() else {}
    same = saved.get("sha256") == digest
    results: dict[str, str] = saved.get("results", {}) if same else {}
    why: dict[str, str] = saved.get("why", {}) if same else {}  # the test that killed it
    todo = mutants(original)
    known = equivalents(name, cfg)
    build = [
        str(BIN / "python"),
        "-c",
        "from punctures.recorder.serial.emulator import build_host_firmware as b; b()",
    ]
    tests = pytest_command(module)
    finished = True
    try:
        for m in todo:
            key = f"{m.line}:{m.start}:{m.operator}:{m.new}"
            if key in results or not execute_now:
                continue
            if time.monotonic() >= deadline:
                finished = False
                break
            path.write_text(m.apply(original))
            if run(["nice", "-n", "19", *build]).returncode != 0:
                results[key] = "incompetent"
            else:
                try:
                    done = run(["nice", "-n", "19", *tests], timeout=float(cfg["timeout"]))
                    results[key] = "survived" if done.returncode == 0 else "killed"
                    failed = [ln for ln in done.stdout.splitlines() if ln.startswith("FAILED")]
                    why[key] = failed[0][:200] if failed else done.stdout[-200:]
                except subprocess.TimeoutExpired:
                    results[key] = "timeout"
            store.write_text(
                json.dumps({"sha256": digest, "results": results, "why": why}, indent=1)
            )
    finally:
        path.write_text(original)
    out = Tally()
    for m in todo:
        outcome = results.get(f"{m.line}:{m.start}:{m.operator}:{m.new}")
        where = f"{module['path']}:{m.line} {m.describe(original)}"
        src = (original.split("\n")[m.line - 1].strip(), nth(original, m.line))
        if outcome is None:
            out.pending += 1
        elif outcome == "survived":
            reason = known.get((m.operator, *src))
            (out.survived if reason is None else out.equivalent).append(
                where if reason is None else f"{where}  [{reason}]"
            )
        else:
            setattr(out, outcome, getattr(out, outcome) + 1)
    return out, finished


def forget_survivors(name: str, module: dict, cfg: dict) -> None:
    """Test the survivors not known to be equivalent again, now (after tests were added
    for them): C ones are dropped and run first by run_c, cosmic-ray ones by retest.py."""
    known = equivalents(name, cfg)
    original = (ROOT / module["path"]).read_text()
    lines = original.split("\n")
    if module.get("kind") == "c":
        from c_mutants import mutants

        store = RUNS / f"{name}.json"
        if not store.exists():
            return
        saved = json.loads(store.read_text())
        for m in mutants(original):
            key = f"{m.line}:{m.start}:{m.operator}:{m.new}"
            text = lines[m.line - 1].strip()
            if saved["results"].get(key) == "survived" and (
                (m.operator, text, nth(original, m.line)) not in known
            ):
                del saved["results"][key]
        store.write_text(json.dumps(saved, indent=1))
        return
    session = RUNS / f"{name}.sqlite"
    if not session.exists():
        return
    dump = run([str(BIN / "cosmic-ray"), "dump", str(session)])
    retry = []
    for line in dump.stdout.splitlines():
        item, result = json.loads(line)
        if result is None or result["test_outcome"] != "survived":
            continue
        (mutation,) = item["mutations"]
        row = mutation["start_pos"][0]
        if (mutation["operator_name"], lines[row - 1].strip(), nth(original, row)) not in known:
            retry.append(item["job_id"])
    command = tests_command(module)
    script = str(Path(__file__).with_name("retest.py"))
    done = run(
        [
            "nice",
            "-n",
            "19",
            str(BIN / "python"),
            script,
            str(session),
            command,
            str(cfg["timeout"]),
            *retry,
        ]
    )
    if done.returncode != 0:
        sys.exit(f"error: {name}: retesting the survivors failed:\n{done.stderr[-2000:]}")


def report(name: str, t: Tally) -> str:
    score = "n/a" if t.score is None else f"{100 * t.score:.1f} %"
    if t.sample:
        score += f" (seeded sample of {t.sample})"
    lines = [
        f"{name}: killed {t.killed}, timeout {t.timeout}, incompetent {t.incompetent}, "
        f"survived {len(t.survived)}, equivalent {len(t.equivalent)}, not run {t.pending} "
        f"(operators left out: {t.skipped}); score {score}"
    ]
    lines += [f"  survived   {s}" for s in t.survived]
    lines += [f"  equivalent {s}" for s in t.equivalent]
    return "\n".join(lines)


def main() -> int:
    cfg = tomllib.loads(CONFIG.read_text())
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"default: all of {', '.join(cfg['modules'])}")
    parser.add_argument("--minutes", type=float, default=0, help="stop after this long (0: none)")
    parser.add_argument("--report-only", action="store_true", help="only report the sessions")
    parser.add_argument(
        "--retry-survivors",
        action="store_true",
        help="run the surviving mutants again (after tests were added for them)",
    )
    parser.add_argument(
        "--sample", type=int, default=0, help="run a seeded random sample of N mutants per module"
    )
    parser.add_argument("--seed", type=int, default=13, help="the sample's seed")
    parser.add_argument(
        "--scratch", default="tree", help="name of the scratch copy (two runs at once need two)"
    )
    args = parser.parse_args()
    global TREE
    TREE = RUNS / args.scratch
    names = args.modules or list(cfg["modules"])
    unknown = [n for n in names if n not in cfg["modules"]]
    if unknown:
        parser.error(f"unknown module {unknown[0]!r}; known: {', '.join(cfg['modules'])}")
    if args.report_only and not TREE.is_dir():
        print(f"error: no mutation run in {TREE}; run `make mutation` first", file=sys.stderr)
        return 2
    RUNS.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        copy_tree()
    deadline = time.monotonic() + (args.minutes * 60 if args.minutes else 1e9)
    below = []
    for name in names:
        module = cfg["modules"][name]
        running = not args.report_only and time.monotonic() < deadline
        if running:
            baseline(name, module)
        if args.retry_survivors:
            forget_survivors(name, module, cfg)
        if module.get("kind") == "c":
            t, finished = run_c(name, module, cfg, deadline, running)
        else:
            toml_path, session = prepare(name, module, cfg, renew=running)
            sample = sample_ids(session, args.sample, args.seed) if args.sample else None
            if not running:
                finished = True
            elif sample is not None:
                finished = execute_sample(module, cfg, session, sample, deadline)
            else:
                finished = execute(toml_path, session, deadline)
            t = tally(name, module, session, cfg, sample)
        print(report(name, t), flush=True)
        if finished and t.pending == 0 and t.score is not None and t.score < cfg["target"]:
            below.append(name)
    if below:
        print(f"below the target of {100 * cfg['target']:.0f} %: {', '.join(below)}")
    return 1 if below else 0


if __name__ == "__main__":
    sys.exit(main())

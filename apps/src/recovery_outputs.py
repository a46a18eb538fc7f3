"""What a recovery run writes: recovery.mcap, recovery.png and summary.json.

`recovery.mcap` is a recording like any other, written through the recorder's
`campaign_recorder.write_session` with the same session facts and protobuf schemas (docs/recording-format.md): the closed-loop holds, the
controller's events with their kind, and the diagnosis sweep's episodes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from punctures.apps.recovery import RecoveryResult
from punctures.recorder.campaign_dir import rig_identity
from punctures.recorder.campaign_recorder import SessionFacts, write_session
from punctures.recorder.hold import EventKind
from punctures.yamlio import dump_yaml

# Events the plot marks with a vertical line: the failure and the controller's verdict.
MARKED_EVENTS = frozenset(
    {EventKind.FAILURE, EventKind.RECOVERED, EventKind.UNREACHABLE, EventKind.UNSETTLED}
)


def write_outputs(result: RecoveryResult, out: Path) -> dict[str, Path]:
    """recovery.mcap (the whole run, `_write_mcap`), recovery.png (Fig. 8-like), summary.json."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "mcap": out / "recovery.mcap",
        "plot": out / "recovery.png",
        "summary": out / "summary.json",
    }
    _write_mcap(result, paths["mcap"])
    plot(result, paths["plot"])
    summary = result.to_dict() | {"files": {k: p.name for k, p in paths.items()}}
    paths["summary"].write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return paths


def _write_mcap(result: RecoveryResult, path: Path) -> None:
    """The run as a recording, through the recorder's `write_session` and its schemas:
    every hold (`/setpoints`, `/pressure`, `/tip_force`, `/valves`), the controller's
    events (`/events`, with their kind) and the sweep's episodes (as in `sweep-N/`), in
    time order; the summary in the `punctures.recovery` metadata record."""
    tl = result.timeline
    episodes = sorted(tl.sweep_episodes, key=lambda item: item[1].start_ns)
    with write_session(
        path,
        _session_facts(result, len(episodes)),
        result.rig,
        with_pressure=True,
        with_force=True,
        with_holds=True,
        metadata={"punctures.recovery": {"summary_json": json.dumps(result.to_dict())}},
    ) as writer:
        holds, events = list(tl.holds), list(tl.events)
        for ep, stream in episodes:  # the holds and events before each episode, then it
            writer.write_holds(
                [h for h in holds if h.start_ns < stream.start_ns],
                [e for e in events if e.t_ns < stream.start_ns],
            )
            holds = [h for h in holds if h.start_ns >= stream.start_ns]
            events = [e for e in events if e.t_ns >= stream.start_ns]
            writer.write_episode(stream, ep)
        writer.write_holds(holds, events)


def _session_facts(result: RecoveryResult, episodes: int) -> SessionFacts:
    """What a recovery recording is of: its "plan" is the scenario and the controller's
    configuration (the `plan.yaml` attachment), its campaign `recovery-<scenario>`."""
    plan_yaml = dump_yaml(
        {
            "recovery": {
                "scenario": dataclasses.asdict(result.scenario),
                "config": result.config.to_dict(),
            }
        }
    )
    sha = hashlib.sha256(plan_yaml.encode()).hexdigest()
    name = f"recovery-{result.scenario.name}"
    return SessionFacts(rig_identity(name, sha, result.seed, result.rig_spec, episodes), plan_yaml)


def plot(result: RecoveryResult, path: Path) -> None:
    """Tip force with f_ref and eps_th, and chamber pressures, over time (paper Fig. 8)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tl, cfg = result.timeline, result.config
    t0 = tl.holds[0].start_ns
    fig, (ax_f, ax_p) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for h in tl.holds:
        if h.force is not None:
            ax_f.plot((h.force.t_ns - t0) * 1e-9, h.force.newton, color="tab:blue", lw=0.6)
    ticks_t = np.asarray(tl.ticks_t_s, dtype=float)
    ticks_f = np.asarray(tl.ticks_force_n, dtype=float)
    for a, b in tl.sweeps:  # no controller ticks during a sweep: break the line there
        ticks_f = np.where((ticks_t > a) & (ticks_t < b), np.nan, ticks_f)
    gaps = np.flatnonzero(np.diff(ticks_t) > 0.5) + 1
    ticks_t = np.insert(ticks_t, gaps, np.nan)
    ticks_f = np.insert(ticks_f, gaps, np.nan)
    ax_f.plot(ticks_t, ticks_f, color="navy", lw=1.0, label="tip force (0.1 s mean)")
    ax_f.axhline(result.f_ref_n, color="k", ls="--", lw=1, label="f_ref")
    ax_f.axhspan(
        result.f_ref_n - cfg.eps_th_n, result.f_ref_n + cfg.eps_th_n, color="0.9", label="± eps_th"
    )
    colors = plt.get_cmap("tab10")
    n_chambers = tl.holds[0].pressure.kpa.shape[1] if tl.holds else 0
    for c in range(n_chambers):
        for j, h in enumerate(tl.holds):
            ax_p.plot(
                (h.pressure.t_ns - t0) * 1e-9,
                h.pressure.kpa[:, c],
                color=colors(c),
                lw=0.7,
                label=f"chamber {c + 1}" if j == 0 else None,
            )
    ax_p.axhline(cfg.pressure_limit_kpa, color="r", ls=":", lw=1, label="pressure limit")
    for ax in (ax_f, ax_p):
        for a, b in tl.sweeps:
            ax.axvspan(a, b, color="gold", alpha=0.25)
        for e in tl.events:
            if e.kind in MARKED_EVENTS:
                ax.axvline(tl.t_s(e.t_ns), color="0.4", lw=0.8, ls="-.")
    ax_f.set_ylabel("tip force (N)")
    ax_p.set_ylabel("gauge pressure (kPa)")
    ax_p.set_xlabel("time (s); shaded: diagnosis sweep")
    ax_f.set_title(f"recovery scenario '{result.scenario.name}': {result.outcome}")
    ax_f.legend(loc="lower left", fontsize=7)
    ax_p.legend(loc="upper left", fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

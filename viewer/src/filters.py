"""Label filters of `punctures view` (--chamber, --working/--punctured, --diameter, ...).

A filter that leaves nothing is a user mistake (exit 2), reported with what the source
does hold, so the next try can succeed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from punctures.errors import InvalidInput
from punctures.recorder.kinds import MAX_CHAMBERS
from punctures.viewer.model import Episode

DIAMETER_TOLERANCE_MM = 1e-3


@dataclass(frozen=True)
class EpisodeFilter:
    """Which episodes to show; empty fields accept everything."""

    chambers: tuple[int, ...] = ()
    label: str | None = None  # "working" | "punctured"
    diameters_mm: tuple[float, ...] = ()
    contact: bool | None = None
    episodes: tuple[str, ...] = field(default=())  # episode ids, or id suffixes such as "/17"
    limit: int | None = None  # at most this many, in source order

    @property
    def active(self) -> bool:
        return bool(
            self.chambers
            or self.label
            or self.diameters_mm
            or self.contact is not None
            or self.episodes
        )

    def describe(self) -> str:
        parts = [f"--chamber {c}" for c in self.chambers]
        if self.label:
            parts.append(f"--{self.label}")
        parts += [f"--diameter {d:g}" for d in self.diameters_mm]
        if self.contact is not None:
            parts.append("--contact" if self.contact else "--no-contact")
        parts += [f"--episode {e}" for e in self.episodes]
        return " ".join(parts)

    def accepts(self, ep: Episode) -> bool:
        return self.accepts_labels(ep.key, ep.chamber, ep.label, ep.diameter_mm, ep.contact)

    def accepts_labels(
        self,
        key: str,
        chamber: int | None,
        label: str | None,
        diameter_mm: float | None,
        contact: bool | None,
    ) -> bool:
        """The same test on bare labels (a report row); None means "not known, accept"."""
        if self.chambers and chamber is not None and chamber not in self.chambers:
            return False
        if self.label and label is not None and label != self.label:
            return False
        if (
            self.diameters_mm
            and diameter_mm is not None
            and not any(abs(diameter_mm - d) <= DIAMETER_TOLERANCE_MM for d in self.diameters_mm)
        ):
            return False
        if self.contact is not None and contact is not None and contact != self.contact:
            return False
        return not self.episodes or any(key == e or key.endswith("/" + e) for e in self.episodes)


def check_filter(flt: EpisodeFilter, n_chambers: int = MAX_CHAMBERS) -> EpisodeFilter:
    """`flt` when its values can select something (`n_chambers`: the source's actuator)."""
    for c in flt.chambers:
        if not 1 <= c <= n_chambers:
            raise InvalidInput("--chamber", f"{c} is not a chamber; chambers are 1 to {n_chambers}")
    for d in flt.diameters_mm:
        if d < 0:
            raise InvalidInput("--diameter", f"{d:g} mm is negative; 0 means no puncture")
    if flt.limit is not None and flt.limit < 1:
        raise InvalidInput("--limit", f"{flt.limit} is not a positive number of episodes")
    return flt


def apply_filter(episodes: Sequence[Episode], flt: EpisodeFilter, source: str) -> list[Episode]:
    """The accepted episodes; none at all is an `InvalidInput` naming what the source has."""
    if not episodes:
        raise InvalidInput(source, "holds no complete episode to show")
    kept = [ep for ep in episodes if flt.accepts(ep)]
    if not kept:
        raise InvalidInput(
            "filters",
            f"no episode of {source} matches {flt.describe()}; it has {summarise(episodes)}",
        )
    if flt.limit is not None:
        kept = kept[: flt.limit]
    return kept


def summarise(episodes: Sequence[Episode]) -> str:
    """`chambers 1, 3; working and punctured; diameters 0, 1.06 mm; contact no`."""
    chambers = sorted({e.chamber for e in episodes})
    labels = sorted({e.label for e in episodes}, reverse=True)
    diameters = sorted({round(e.diameter_mm, 3) for e in episodes})
    contact = sorted({e.contact for e in episodes})
    return (
        f"{len(episodes)} episodes, chambers {', '.join(map(str, chambers))}; "
        f"{' and '.join(labels)}; diameters {', '.join(f'{d:g}' for d in diameters)} mm; "
        f"contact {'/'.join('yes' if c else 'no' for c in contact)}"
    )

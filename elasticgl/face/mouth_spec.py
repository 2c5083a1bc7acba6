"""The ``[mouth]`` table of a preset and the sides of its vectors (docs/mouth.md).

A preset with a ``[mouth]`` table opens the mouth: its vectors each move the upper face,
the lower face (lower lip, chin, jaw) or both, and ``jaw`` drops the lower face by that
many IOD at intensity 1. Without the table every vector moves both sides: the render is
the one-sided warp, exactly.

    [mouth]
    jaw = 0.3            # IOD the middle of the lower lip drops (0-0.6)
    gap = 0.17           # the inner lips part at least this far (IOD, 0-0.6; optional):
                         # on a face where the vectors and the jaw part them less, the
                         # jaw drops the rest
    close = 1.0          # how much of a start's own opening (a smile's teeth) the lower
                         # lip closes (0-1.2; optional): 1 meets the upper lip
    source = "auto"      # where the interior comes from (optional): auto, procedural,
                         # donor:NAME, or a photo's path (relative to the preset)

A table with only ``close`` (a closed-lip expression such as sad or anger) keeps every
vector on both sides: on a closed start it renders as the one-sided warp, exactly; on an
open one the lower lip rises over the teeth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from elasticgl.errors import UserError
from elasticgl.io.tomlfile import check_keys, get_number

MOUTH_KEYS = ("jaw", "gap", "close", "source")
#: the largest jaw drop a preset may ask for, IOD (a wide yawn is about 0.6)
MAX_JAW = 0.6
#: the most of a start's own opening the lower lip may close (a little more than 1 presses
#: the lips together)
MAX_CLOSE = 1.2
#: landmarks whose vectors move the upper side by default: the upper lip (outer and inner)
UPPER_LANDMARKS = frozenset({49, 50, 51, 52, 53, 61, 62, 63})
#: ... and the lower side: the lower lip and the jaw line from cheek to cheek
LOWER_LANDMARKS = frozenset({55, 56, 57, 58, 59, 65, 66, 67, *range(3, 14)})
#: the values ``--mouth`` and a scene's or preset's ``mouth`` take besides a photo's path
MOUTH_MODES = ("auto", "closed", "procedural")


def default_side(indices: tuple[int, ...]) -> str:
    """The side a vector anchored on ``indices`` moves when it names none: ``"upper"`` when
    every index is on the upper lip, ``"lower"`` when every one is on the lower lip or the
    jaw, else ``"both"`` (the corners, the cheeks, everything above)."""
    found = set(indices)
    if found and found <= UPPER_LANDMARKS:
        return "upper"
    if found and found <= LOWER_LANDMARKS:
        return "lower"
    return "both"


@dataclass(frozen=True)
class PresetMouth:
    """A preset's ``[mouth]`` table: the jaw drop and the least gap (IOD), how much of an
    open start the lips close, and the interior's source, if named."""

    jaw: float = 0.0
    source: str | None = None
    gap: float = 0.0
    close: float = 0.0

    @property
    def close_only(self) -> bool:
        """Whether the table only closes an open start (its vectors move both sides)."""
        return self.close > 0 and self.jaw == 0 and self.gap == 0 and self.source is None

    def to_table(self) -> dict[str, Any]:
        """The TOML table (round-trips through :func:`parse_mouth`)."""
        table: dict[str, Any] = {} if self.close_only else {"jaw": self.jaw}
        if self.gap > 0:
            table["gap"] = self.gap
        if self.close > 0:
            table["close"] = self.close
        if self.source is not None:
            table["source"] = self.source
        return table


def check_mouth_mode(value: Any, *, where: str) -> str:
    """``value`` if it is a mouth source (module docstring), else a one-line UserError."""
    if not isinstance(value, str) or not value.strip() or "\n" in value:
        raise UserError(
            f"{where}: mouth must be auto, closed, procedural, donor:NAME or a photo's "
            f"path, got {value!r}"
        )
    if value.startswith("donor:"):
        from elasticgl.face.donors import donor_names

        name = value.split(":", 1)[1]
        if name not in donor_names():
            raise UserError(
                f"{where}: no bundled donor mouth {name!r} (donors: {', '.join(donor_names())})"
            )
    return value


def parse_mouth(table: Any, *, where: str) -> PresetMouth:
    """A ``[mouth]`` table to a :class:`PresetMouth`; errors name ``where``."""
    if not isinstance(table, dict):
        raise UserError(f"{where}: must be a table, got {table!r}")
    check_keys(table, MOUTH_KEYS, where=where)
    jaw = get_number(table, "jaw", where=where, default=0.0, minimum=0.0, maximum=MAX_JAW)
    gap = get_number(table, "gap", where=where, default=0.0, minimum=0.0, maximum=MAX_JAW)
    close = get_number(table, "close", where=where, default=0.0, minimum=0.0, maximum=MAX_CLOSE)
    source = table.get("source")
    if source is not None:
        source = check_mouth_mode(source, where=where)
        if source == "closed":
            raise UserError(
                f"{where}: 'source' = \"closed\" contradicts the [mouth] table; drop the table"
            )
    return PresetMouth(jaw, source, gap, close)

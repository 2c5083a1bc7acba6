"""The bundled library of real open mouths (``elasticgl/data/mouths``, docs/mouth.md).

Each donor is a small crop of a public-domain photograph around an open mouth (its IOD
scaled to 80 px), its inner-lip landmarks 48-67 in the crop's pixels, and the Lab
statistics of that face's skin, lips and sclera measured on the whole photograph (the
crop alone has no cheeks or eyes), so its interior can be moved into another face's light.
Sources and licences: ``elasticgl/data/mouths/README.md``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from elasticgl.core.mouth import MouthSeam, seam_from_landmarks
from elasticgl.errors import UserError
from elasticgl.resources import data_dir


@dataclass(frozen=True, eq=False)
class Donor:
    """One bundled open mouth: its crop (uint8 RGB), seam and face colours (Lab)."""

    name: str
    image: np.ndarray
    seam: MouthSeam
    skin: np.ndarray
    skin_std: np.ndarray
    lips: np.ndarray
    sclera: np.ndarray

    @property
    def shape(self) -> tuple[float, float]:
        """Its mouth's shape in IOD: the inner lips' gap at the middle, the corners' distance."""
        seam = self.seam
        return (float(seam.gap(np.array([0.0]))[0] / seam.iod), 2.0 * seam.half / seam.iod)


def _folder() -> Path:
    return data_dir() / "mouths"


@cache
def donor_names() -> tuple[str, ...]:
    """The bundled donors' names, sorted."""
    return tuple(sorted(p.stem for p in _folder().glob("*.json")))


@cache
def load_donor(name: str) -> Donor:
    """The bundled donor ``name`` (a UserError naming the donors if there is none)."""
    from elasticgl.io.images import read_image

    if name not in donor_names():
        raise UserError(f"no bundled donor mouth {name!r} (donors: {', '.join(donor_names())})")
    meta = json.loads((_folder() / f"{name}.json").read_text(encoding="utf-8"))
    image = read_image(_folder() / meta["image"])
    points = np.zeros((68, 2))
    points[48:68] = np.array(meta["mouth_landmarks_48_67"], dtype=np.float64)
    seam = seam_from_landmarks(points, float(meta["iod"]), open_margin=0.0)
    return Donor(
        name,
        image[..., :3],
        seam,
        np.array(meta["skin_lab"]),
        np.array(meta["skin_lab_std"]),
        np.array(meta["lips_lab"]),
        np.array(meta["sclera_lab"]),
    )


def choose_donor(opening: tuple[float, float]) -> Donor:
    """The donor whose mouth's shape (gap, width in IOD) is nearest ``opening``: a wide
    smile's narrow opening gets a smile's teeth, a dropped jaw an open mouth's."""
    donors = [load_donor(n) for n in donor_names()]
    return min(donors, key=lambda d: math.dist(d.shape, opening))

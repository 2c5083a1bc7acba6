"""Reading a preset's detail photo and its landmarks: the file I/O of placement.

:func:`read_detail_source` reads the photo a preset's ``[detail]`` table names (or the
``--detail`` photo that replaces it) and its landmarks (given, bundled or detected by
:func:`elasticgl.face.landmarks.landmarks_for_image`), so that
:mod:`elasticgl.face.placement` stays pure geometry. For the ratio-image transfer
(``--detail-mode ratio``, docs/method.md E8) it reads the table's ``ratio_photo`` and its
own neutral ``ratio_neutral`` instead: a bundled pair (:data:`RATIO_PHOTOS`, in
``elasticgl/data/ratio``) or files.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from elasticgl.errors import UserError

from elasticgl.face.landmarks import landmarks_for_image, load_landmarks
from elasticgl.io.images import read_image

if TYPE_CHECKING:
    from elasticgl.core.detail import DetailTransfer
    from elasticgl.face.preset_model import PresetDetail


#: The bundled photos of the ratio transfer: name -> (image, landmarks), in
#: ``elasticgl/data/ratio`` (its README gives each file's source and licence). A pair is
#: an expressive photo and the same person's neutral one.
RATIO_PHOTOS = {
    "obama_smiling": ("ratio/obama_smiling.jpg", "ratio/obama_smiling.landmarks.json"),
    "obama_neutral": ("ratio/obama_neutral.jpg", "ratio/obama_neutral.landmarks.json"),
}


def bundled_ratio_photos() -> dict[str, tuple[Path, Path]]:
    """The bundled photos of the ratio transfer: name -> (image path, landmark path)."""
    from elasticgl.resources import data_dir

    root = data_dir()
    return {name: (root / img, root / pts) for name, (img, pts) in RATIO_PHOTOS.items()}


@dataclass(frozen=True)
class DetailSource:
    """A detail photo read for placement: its file, its pixels and its (68, 2) landmarks;
    for the ratio transfer (``transfer = "ratio"``) also the neutral photo and its."""

    path: Path
    image: np.ndarray
    points: np.ndarray
    transfer: DetailTransfer = "bands"
    neutral: np.ndarray | None = None
    neutral_points: np.ndarray | None = None


def _same_path(a: str | os.PathLike[str] | None, b: str | os.PathLike[str] | None) -> bool:
    """Whether two paths hold the same photo: one file, or two copies byte for byte."""
    from stat import S_ISREG

    if a is None or b is None:
        return False
    try:
        first, second = Path(a).resolve(), Path(b).resolve()
        if first == second:
            return True
        one, two = first.stat(), second.stat()
        if not (S_ISREG(one.st_mode) and S_ISREG(two.st_mode)) or one.st_size != two.st_size:
            return False  # a pipe or a device is never read here
        return first.read_bytes() == second.read_bytes()
    except (OSError, RuntimeError):  # RuntimeError: a symlink loop (Path.resolve)
        return False


def _photo_and_points(path: Path, landmarks: Path | None) -> tuple[np.ndarray, np.ndarray]:
    image = read_image(path)
    if landmarks is not None:
        return image, load_landmarks(landmarks)
    try:
        return image, landmarks_for_image(path, image, hint="--detail-mode bands")
    except UserError as exc:
        raise UserError(f"ratio photo {path}: {exc}") from None


def read_ratio_source(
    spec: PresetDetail,
    *,
    image_path: str | os.PathLike[str] | None,
    name: str,
    notes: list[str],
) -> DetailSource | None:
    """The expressive photo and its own neutral of a preset's ratio transfer (docs/method.md
    E8), with their landmarks (bundled or detected); None, with a note, when the preset has
    no such pair (``name`` is the preset's, for the note) or one of them is the image."""
    if spec.ratio_photo_path is None or spec.ratio_neutral_path is None:
        notes.append(
            f"preset {name!r} has no ratio-image source (ratio_photo and ratio_neutral in "
            "its [detail] table): no detail with --detail-mode ratio"
        )
        return None
    for photo in (spec.ratio_photo_path, spec.ratio_neutral_path):
        if _same_path(photo, image_path):
            notes.append(
                f"detail skipped: the ratio photo {photo.name} is the image itself "
                "(its own expression detail is already there)"
            )
            return None
    image, points = _photo_and_points(spec.ratio_photo_path, spec.ratio_photo_landmarks_path)
    neutral, neutral_points = _photo_and_points(
        spec.ratio_neutral_path, spec.ratio_neutral_landmarks_path
    )
    return DetailSource(
        spec.ratio_photo_path,
        image,
        points,
        transfer="ratio",
        neutral=neutral,
        neutral_points=neutral_points,
    )


def read_detail_source(
    spec: PresetDetail,
    *,
    detail_photo: str | os.PathLike[str] | None,
    detail_landmarks: np.ndarray | str | os.PathLike[str] | None,
    image_path: str | os.PathLike[str] | None,
    notes: list[str],
    detail_mode: DetailTransfer | None = None,
    name: str = "",
) -> DetailSource | None:
    """Read the detail photo of a preset's ``[detail]`` table (or the ``--detail`` photo
    that replaces it) and its landmarks (given, bundled or detected).

    ``detail_mode`` (``--detail-mode``; None: the table's own ``transfer``) ``"ratio"``
    reads the table's ratio pair instead (:func:`read_ratio_source`); ``--detail PHOTO``
    is one photo, not a pair, and is refused with it.

    None, with a note, when there is no photo to take detail from or the photo is the
    image itself (``image_path``: the same file, or a byte-identical copy).
    """
    if (detail_mode or spec.transfer) == "ratio":
        if detail_photo is not None:
            raise UserError(
                "--detail PHOTO gives one photo; --detail-mode ratio takes an expressive "
                "photo and its own neutral from the preset (ratio_photo, ratio_neutral): "
                "use --detail-mode bands with --detail"
            )
        return read_ratio_source(spec, image_path=image_path, name=name, notes=notes)
    if detail_photo is not None:
        photo: Path = Path(detail_photo)
        given = detail_landmarks
    elif spec.photo_path is not None:
        photo = spec.photo_path
        given = detail_landmarks if detail_landmarks is not None else spec.landmarks_path
    else:
        return None  # this preset takes detail only from a photo the user gives
    if _same_path(photo, image_path):
        notes.append(
            f"detail skipped: the detail photo {photo.name} is the image itself "
            "(its own expression detail is already there)"
        )
        return None
    image = read_image(photo)
    if given is None:
        try:
            source_pts = landmarks_for_image(photo, image, hint="--detail-landmarks FILE")
        except UserError as exc:  # name the detail photo, not only "the image"
            raise UserError(f"detail photo {photo}: {exc}") from None
    elif isinstance(given, (str, os.PathLike)):
        source_pts = load_landmarks(given)
    else:
        source_pts = np.asarray(given, dtype=np.float64)
    return DetailSource(photo, image, source_pts)

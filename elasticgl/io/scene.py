"""Scene files: pixel-space control vectors (and an optional detail section) in TOML.

version = 1                 # optional
image = "face.jpg"          # optional: the image the scene was made for (relative path)
protect = "mask.png"        # optional: white where the photo must stay still (4.12)

[[control]]
x = 233.5                   # control point P1, pixels
y = 281.5
sigma = 12.0                # pixels, > 0
d0 = 7.0                    # pixels, >= 0
angle = 120.0               # degrees CCW on screen from +x ... or:
# toward = [220.0, 270.0]   # the paper's direction point P2
# sigma_q = 8.0             # optional, across the direction (E1)
# side = "lower"            # optional, with [mouth]: the side of the mouth seam it moves

[mouth]                     # optional: the lips may part (docs/mouth.md), as a preset's
jaw = 0.3                   # the jaw drop, interocular distances (default 0)
# source = "donor:open"     # the interior's source under --mouth auto

[detail]                    # optional, see elasticgl.face.detail
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.io.tomlfile import check_keys, get_number, get_point, load_toml, write_toml

SCENE_VERSION = 1
CONTROL_KEYS = ("x", "y", "sigma", "d0", "angle", "toward", "sigma_q", "side")
TOP_KEYS = ("version", "image", "protect", "description", "control", "detail", "mouth")
#: the values of a vector's ``side``: which side of the mouth seam it moves
SIDES = ("upper", "lower", "both")


@dataclass(frozen=True)
class Scene:
    """A parsed scene file: vectors in pixels, the raw ``[detail]`` table, where it came from.

    The ``[detail]`` table becomes a detail spec in the face layer:
    :func:`elasticgl.face.detail.scene_detail` (this module imports no face code).
    """

    controls: tuple[ControlVector, ...]
    path: Path | None = None
    image: Path | None = None
    detail_table: dict[str, Any] | None = None
    #: a protect mask (white = keep still, docs/method.md 4.12), relative paths resolved
    protect: Path | None = None
    #: each vector's ``side`` ("upper", "lower", "both"), None where it names none (then
    #: its position on the nearest face decides: elasticgl.face.scene_mouth); () for none
    sides: tuple[str | None, ...] = ()
    #: the raw ``[mouth]`` table (parsed in the face layer, as a preset's), or None: closed
    mouth_table: dict[str, Any] | None = None


def parse_control(table: Any, *, where: str) -> ControlVector:
    """One ``[[control]]`` table to a :class:`ControlVector`; errors name ``where``."""
    if not isinstance(table, dict):
        raise UserError(f"{where}: must be a table, got {table!r}")
    check_keys(table, CONTROL_KEYS, where=where)
    x = get_number(table, "x", where=where)
    y = get_number(table, "y", where=where)
    sigma = get_number(table, "sigma", where=where, exclusive_minimum=0.0)
    d0 = get_number(table, "d0", where=where, minimum=0.0)
    sigma_q = (
        get_number(table, "sigma_q", where=where, exclusive_minimum=0.0)
        if "sigma_q" in table
        else None
    )
    has_toward, has_angle = "toward" in table, "angle" in table
    if has_toward == has_angle:
        raise UserError(f"{where}: give exactly one of 'angle' (degrees) and 'toward' ([x, y])")
    toward = get_point(table, "toward", where=where) if has_toward else None
    angle = get_number(table, "angle", where=where) if has_angle else None
    try:
        return ControlVector(x, y, sigma, d0, toward=toward, angle=angle, sigma_q=sigma_q)
    except ValueError as exc:
        raise UserError(f"{where}: {exc}") from None


def load_scene(path: str | os.PathLike[str]) -> Scene:
    """Read a scene file.

    Raises
    ------
    UserError
        Missing file, TOML syntax error (with its line), unknown key, wrong type or
        invalid value; the message names the file and the control's index.
    """
    path = Path(path)
    data = load_toml(path, what="scene file")
    check_keys(data, TOP_KEYS, where=str(path))
    version = data.get("version", SCENE_VERSION)
    if version != SCENE_VERSION:
        raise UserError(f"{path}: 'version' must be {SCENE_VERSION}, got {version!r}")
    raw = data.get("control", [])
    if not isinstance(raw, list):
        raise UserError(f"{path}: 'control' must be an array of tables ([[control]])")
    controls = tuple(
        parse_control(table, where=f"{path}: control #{k + 1}") for k, table in enumerate(raw)
    )
    sides = tuple(
        parse_side(table, where=f"{path}: control #{k + 1}") for k, table in enumerate(raw)
    )
    mouth = data.get("mouth")
    if mouth is not None and not isinstance(mouth, dict):
        raise UserError(f"{path}: 'mouth' must be a table ([mouth] with jaw, source)")
    image = data.get("image")
    if image is not None and not isinstance(image, str):
        raise UserError(f"{path}: 'image' must be a string path, got {image!r}")
    protect = data.get("protect")
    if protect is not None and (not isinstance(protect, str) or not protect):
        raise UserError(f"{path}: 'protect' must be a string path to a mask, got {protect!r:.60}")
    detail = data.get("detail")
    if detail is not None and not isinstance(detail, dict):
        raise UserError(f"{path}: 'detail' must be a table ([detail])")
    return Scene(
        controls=controls,
        path=path,
        image=(path.parent / image) if image else None,
        detail_table=detail,
        protect=(path.parent / protect) if protect else None,
        sides=sides if any(side is not None for side in sides) else (),
        mouth_table=mouth,
    )


def has_mouth(path: str | os.PathLike[str] | None) -> bool:
    """Whether the scene file at ``path`` has a ``[mouth]`` table (its lips may part, on
    the photo's faces); False for None. Errors as :func:`load_scene`."""
    return path is not None and load_scene(path).mouth_table is not None


def parse_side(table: dict[str, Any], *, where: str) -> str | None:
    """A ``[[control]]`` table's ``side``, None where it names none."""
    side = table.get("side")
    if side is not None and side not in SIDES:
        raise UserError(f'{where}: \'side\' must be "upper", "lower" or "both", got {side!r:.40}')
    return side


def control_to_table(c: ControlVector, side: str | None = None) -> dict[str, Any]:
    """A :class:`ControlVector` (and its ``side``, if named) as a ``[[control]]`` table
    (round-trips exactly)."""
    table: dict[str, Any] = {"x": c.x, "y": c.y, "sigma": c.sigma, "d0": c.d0}
    if c.toward is not None:
        table["toward"] = [c.toward[0], c.toward[1]]
    else:
        table["angle"] = c.angle
    if c.sigma_q != c.sigma:
        table["sigma_q"] = c.sigma_q
    if side is not None:
        table["side"] = side
    return table


#: Keys of a ``[detail]`` table that hold a file path (relative to the scene file).
DETAIL_PATH_KEYS = ("source",)


def rebase_detail_table(
    table: dict[str, Any], *, base_dir: str | os.PathLike[str], new_dir: str | os.PathLike[str]
) -> dict[str, Any]:
    """A copy of a ``[detail]`` table whose relative paths are relative to ``new_dir``.

    ``base_dir`` is the folder the table's relative paths are relative to now (the folder
    of the scene file it was read from); absolute paths stay as they are.
    """
    out = dict(table)
    for key in DETAIL_PATH_KEYS:
        value = out.get(key)
        if isinstance(value, str) and value and not Path(value).is_absolute():
            target = (Path(base_dir) / value).resolve()
            try:
                out[key] = Path(os.path.relpath(target, Path(new_dir).resolve())).as_posix()
            except ValueError:  # another drive (Windows): no relative path exists
                out[key] = target.as_posix()
    return out


def save_scene(
    path: str | os.PathLike[str],
    controls: Sequence[ControlVector],
    *,
    image: str | None = None,
    detail_table: dict[str, Any] | None = None,
    base_dir: str | os.PathLike[str] | None = None,
    sides: Sequence[str | None] = (),
    mouth_table: dict[str, Any] | None = None,
) -> None:
    """Write a scene file atomically; numbers round-trip exactly.

    ``base_dir`` is the folder that ``detail_table``'s relative paths (its ``source``) are
    relative to, usually the folder of the scene file it came from: they are rewritten
    relative to the new file's folder (absolute paths stay absolute). None: they are
    written as given (already relative to ``path``'s folder). ``sides`` (one per vector,
    None: unnamed) and ``mouth_table`` (a ``[mouth]`` table) are written when given.
    """
    data: dict[str, Any] = {"version": SCENE_VERSION}
    if image:
        data["image"] = image
    named = list(sides) + [None] * (len(controls) - len(sides))
    data["control"] = [control_to_table(c, side) for c, side in zip(controls, named, strict=True)]
    if mouth_table:
        data["mouth"] = dict(mouth_table)
    if detail_table:
        if base_dir is not None:
            detail_table = rebase_detail_table(
                detail_table, base_dir=base_dir, new_dir=Path(path).resolve().parent
            )
        data["detail"] = detail_table
    write_toml(path, data, comments={"": "elasticgl scene: control vectors in pixels"})


def scene_mismatch(
    scene: Scene, image_path: str | os.PathLike[str] | None, shape: tuple[int, ...]
) -> str | None:
    """A one-line warning when a pixel scene does not look made for this image, else None.

    A scene names the image it was made for (``image = ...``): another image of a different
    size gets a warning (its vectors are in the other image's pixels). A scene without
    ``image`` gets one when some control point lies outside this image.
    """
    height, width = int(shape[0]), int(shape[1])
    where = scene.path if scene.path is not None else "<scene>"
    if scene.image is not None:
        same = False
        if image_path is not None:
            try:
                same = Path(image_path).resolve() == scene.image.resolve()
            except OSError:
                same = False
        if not same:
            try:
                from PIL import Image

                with Image.open(scene.image) as img:
                    made_for = img.size
            except (OSError, ValueError):
                made_for = None  # the scene's photo is not at hand: nothing to compare
            if made_for is not None and made_for != (width, height):
                return (
                    f"{where} was made for {scene.image.name} ({made_for[0]}x{made_for[1]}), "
                    f"not this {width}x{height} image: its vectors are in that image's pixels"
                )
    outside = [
        k
        for k, c in enumerate(scene.controls)
        if not (0.0 <= c.x <= width and 0.0 <= c.y <= height)
    ]
    if outside:
        first = scene.controls[outside[0]]
        return (
            f"{where}: {len(outside)} of {len(scene.controls)} control points lie outside the "
            f"{width}x{height} image (vector {outside[0]} at ({first.x:g}, {first.y:g})); "
            "was the scene made for another image?"
        )
    return None

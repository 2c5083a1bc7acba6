"""A scene file's ``[detail]`` table: its keys and their parsing (the format is in
:mod:`elasticgl.face.detail`'s docstring)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from PIL import Image, UnidentifiedImageError

from elasticgl.errors import UserError
from elasticgl.io.files import MAX_IMAGE_BYTES, check_regular_file
from elasticgl.face.detail_regions import DEFAULT_FEATHER, DEFAULT_MODE, Region, _nonnegative


DETAIL_KEYS = (
    "source",
    "points_source",
    "points_target",
    "levels",
    "first_level",
    "mode",
    "strength",
    "feather",
    "region",
    "transfer",
    "neutral",
    "points_neutral",
)


REGION_KEYS = ("polygon", "feather")


def parse_detail_table(table: Mapping[str, Any], *, file: Path) -> dict[str, Any]:
    """The keyword arguments of a :class:`~elasticgl.face.detail.DetailSpec` from a scene
    file's ``[detail]`` table (``source`` resolved relative to ``file``); the spec's own
    checks run when it is made, then :func:`check_source_image`.

    Raises
    ------
    UserError
        One line naming ``file`` and the key (see :meth:`DetailSpec.from_table`).
    """
    where = f"{file}: [detail]"
    if not isinstance(table, Mapping):
        raise UserError(f"{where}: must be a table")
    for key in table:
        if key not in DETAIL_KEYS:
            raise UserError(f"{where}: unknown key '{key}' (allowed: {', '.join(DETAIL_KEYS)})")
    for key in ("source", "points_source", "points_target", "region"):
        if key not in table:
            what = "[[detail.region]] table" if key == "region" else f"key '{key}'"
            raise UserError(f"{where}: missing {what}")

    source_value = table["source"]
    if not isinstance(source_value, str) or not source_value:
        raise UserError(f"{where}: 'source' must be an image path, got {source_value!r}")
    source = _photo(table, "source", file=file, where=where)
    neutral = None
    if "neutral" in table:
        neutral = _photo(table, "neutral", file=file, where=where)

    def parse(key: str, check: Any, default: Any) -> Any:
        try:
            return check(table.get(key, default))
        except ValueError as exc:
            raise UserError(f"{where}: '{key}' {exc}") from None

    feather = parse("feather", _nonnegative, DEFAULT_FEATHER)
    regions_value = table["region"]
    if not isinstance(regions_value, list) or not regions_value:
        raise UserError(f"{where}: 'region' must be one or more [[detail.region]] tables")
    regions = []
    for number, item in enumerate(regions_value, start=1):
        at = f"{file}: [[detail.region]] {number}"
        if not isinstance(item, Mapping):
            raise UserError(f"{at}: must be a table with 'polygon'")
        for key in item:
            if key not in REGION_KEYS:
                raise UserError(f"{at}: unknown key '{key}' (allowed: {', '.join(REGION_KEYS)})")
        if "polygon" not in item:
            raise UserError(f"{at}: missing key 'polygon'")
        try:
            region_feather = _nonnegative(item.get("feather", feather))
        except ValueError as exc:
            raise UserError(f"{at}: 'feather' {exc}") from None
        try:
            regions.append(Region(item["polygon"], region_feather))
        except ValueError as exc:
            raise UserError(f"{at}: 'polygon' {exc}") from None

    kwargs = dict(
        source=source,
        points_source=table["points_source"],
        points_target=table["points_target"],
        regions=tuple(regions),
        levels=table.get("levels", 1),
        mode=table.get("mode", DEFAULT_MODE),
        strength=table.get("strength", 1.0),
        first_level=table.get("first_level", 0),
        origin=where,
        transfer=table.get("transfer", "bands"),
        neutral=neutral,
        points_neutral=table.get("points_neutral"),
    )
    return kwargs


def _photo(table: Mapping[str, Any], key: str, *, file: Path, where: str) -> Path:
    """The photo ``table[key]`` names, relative to the scene ``file``: a regular file."""
    value = table[key]
    if not isinstance(value, str) or not value:
        raise UserError(f"{where}: '{key}' must be an image path, got {value!r}")
    path = (Path(file).parent / value).resolve()  # relative to the scene file
    if not path.exists():
        raise UserError(f"{where}: '{key}': no such file {path}")
    try:  # a folder, pipe or device: named, never opened
        check_regular_file(path, what="detail source photo", limit=MAX_IMAGE_BYTES)
    except UserError as exc:
        raise UserError(f"{where}: '{key}': {exc}") from None
    return path


def check_source_image(source: Path, *, file: Path, key: str = "source") -> None:
    """A one-line error when the scene's detail ``source`` (or another photo ``key``) is
    not an image Pillow reads."""
    where = f"{file}: [detail]"
    try:
        with Image.open(source) as img:
            img.size  # noqa: B018 - opening checks the file is an image
    except (OSError, UnidentifiedImageError) as exc:
        raise UserError(f"{where}: '{key}': cannot read {source} ({exc})") from None

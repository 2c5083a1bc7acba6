"""68-point facial landmarks: files, automatic detection, the bundled faces, overlays.

The layout is the iBUG / Multi-PIE 68-point one that CK+ ships (0-based indices):

====== ======================================================================
0-16   jaw, from the image's left (subject's right ear) to the image's right
17-21  subject's right brow (image left), 22-26 subject's left brow
27-30  nose bridge, top to tip; 31-35 nose base, image left to right
36-41  subject's right eye (image left), 42-47 subject's left eye
48-59  outer lip contour (48 and 54 are the mouth corners), 60-67 inner contour
====== ======================================================================

Points are in elasticgl pixel coordinates: x right, y down, origin at the image's
top-left corner, the centre of pixel (col i, row j) at (i + 0.5, j + 0.5).

This module uses NumPy and Pillow only; dlib is imported lazily by
`detect_landmarks` (the optional ``elasticgl[landmarks]`` extra).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from elasticgl.errors import UserError
from elasticgl.io.files import check_nesting, read_bytes
from elasticgl.io.images import (
    WRITE_FORMATS,
    atomic_output,
    check_output,
    check_not_input,
    read_image,
    write_image,
)
from elasticgl.resources import data_dir

#: Number of points in the iBUG / Multi-PIE layout.
N_LANDMARKS = 68

JAW: tuple[int, ...] = tuple(range(0, 17))
#: The subject's right brow, which appears on the image's left.
RIGHT_BROW: tuple[int, ...] = tuple(range(17, 22))
LEFT_BROW: tuple[int, ...] = tuple(range(22, 27))
#: Nose bridge (27-30, top to tip) then the nose base (31-35).
NOSE: tuple[int, ...] = tuple(range(27, 36))
NOSE_BRIDGE: tuple[int, ...] = tuple(range(27, 31))
#: The subject's right eye (image left): 36 outer corner, 39 inner corner.
RIGHT_EYE: tuple[int, ...] = tuple(range(36, 42))
#: The subject's left eye (image right): 42 inner corner, 45 outer corner.
LEFT_EYE: tuple[int, ...] = tuple(range(42, 48))
#: Outer lip contour; 48 and 54 are the mouth corners, 51 the top, 57 the bottom.
MOUTH_OUTER: tuple[int, ...] = tuple(range(48, 60))
#: Inner lip contour; 60 and 64 are the inner corners.
MOUTH_INNER: tuple[int, ...] = tuple(range(60, 68))

#: Named groups, in index order (used by `draw_landmarks` and documentation).
GROUPS: dict[str, tuple[int, ...]] = {
    "jaw": JAW,
    "right_brow": RIGHT_BROW,
    "left_brow": LEFT_BROW,
    "nose": NOSE,
    "right_eye": RIGHT_EYE,
    "left_eye": LEFT_EYE,
    "mouth_outer": MOUTH_OUTER,
    "mouth_inner": MOUTH_INNER,
}


def _mirror_index() -> tuple[int, ...]:
    pairs = [(i, 16 - i) for i in range(8)]  # jaw; 8 (chin) maps to itself
    pairs += [(17 + k, 26 - k) for k in range(5)]  # brows
    pairs += [(31, 35), (32, 34)]  # nose base; 27-30 and 33 lie on the centre line
    pairs += [(36, 45), (37, 44), (38, 43), (39, 42), (40, 47), (41, 46)]  # eyes
    pairs += [(48, 54), (49, 53), (50, 52), (55, 59), (56, 58)]  # outer lips; 51, 57 centre
    pairs += [(60, 64), (61, 63), (65, 67)]  # inner lips; 62, 66 centre
    table = list(range(N_LANDMARKS))
    for a, b in pairs:
        table[a], table[b] = b, a
    return tuple(table)


#: ``MIRROR_INDEX[i]`` is the left-right twin of landmark ``i`` (an involution). A face
#: flipped horizontally has landmarks ``flipped = points[MIRROR_INDEX]`` with x -> W - x.
MIRROR_INDEX: tuple[int, ...] = _mirror_index()

#: The model file that `detect_landmarks` uses, from the ``face_recognition_models`` package.
PREDICTOR_FILE = "shape_predictor_68_face_landmarks.dat"
#: The ``source`` field written into detected landmark files.
DLIB_SOURCE = "dlib shape_predictor_68_face_landmarks"

#: The flag that gives a face's landmarks by hand, named in detection errors (commands and
#: photos with another flag pass theirs: ``--landmarks-neutral FILE``, ``--detail-landmarks FILE``).
LANDMARKS_HINT = "--landmarks FILE"

#: ``face=ALL_FACES`` (``--face all``): every detected face.
ALL_FACES = "all"


def _install_hint(hint: str) -> str:
    return f"pip install 'elasticgl[landmarks]', or give the points with {hint}"


#: Loaded dlib detector and predictor, keyed by the predictor's path.
_MODEL_CACHE: dict[str, tuple[Any, Any]] = {}

#: The bundled sample faces: name -> (image file, landmark file) inside `data_dir()`.
_BUNDLED = {
    "hopper": ("hopper.jpg", "hopper.landmarks.json"),
    "astronaut": ("astronaut.png", "astronaut.landmarks.json"),
}


def mirror_landmarks(points: np.ndarray, width: float) -> np.ndarray:
    """Landmarks of the horizontally flipped image (x -> ``width`` - x, twins swapped).

    Parameters
    ----------
    points : (68, 2) float array, pixels
    width : image width in pixels
    """
    pts = _as_points(points)
    out = pts[list(MIRROR_INDEX)].copy()
    out[:, 0] = width - out[:, 0]
    return out


def _as_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape != (N_LANDMARKS, 2):
        raise ValueError(f"landmarks must have shape ({N_LANDMARKS}, 2), not {pts.shape}")
    return pts


# --------------------------------------------------------------------------- files


def _check_count(path: Path, count: int) -> None:
    if count != N_LANDMARKS:
        raise UserError(
            f"{path}: found {count} landmark points, {N_LANDMARKS} are required "
            "(the iBUG/Multi-PIE 68-point layout)"
        )


#: what a landmark file holds, for the message about a file that is not one
_EXPECTED = f"expected JSON {{\"landmarks\": [[x, y], ...]}} or {N_LANDMARKS} lines of 'x y'"


def _parse_json(path: Path, text: str) -> np.ndarray:
    # Messages name the file, the place and the kind of problem, never the file's content:
    # a path to some other file (a preset's `landmarks = "/etc/passwd"`) reveals nothing.
    check_nesting(path, text, what="landmark file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(
            f"{path}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    if not isinstance(data, dict) or "landmarks" not in data:
        raise UserError(f'{path}: no "landmarks" key; not a landmark file ({_EXPECTED})')
    items = data["landmarks"]
    if not isinstance(items, list):
        raise UserError(
            f'{path}: "landmarks" must be a list of [x, y] pairs, not {type(items).__name__}'
        )
    _check_count(path, len(items))
    out = np.empty((N_LANDMARKS, 2), dtype=np.float64)
    for i, item in enumerate(items):
        if not isinstance(item, list) or len(item) != 2:
            raise UserError(f"{path}: landmark {i} must be a pair [x, y], not a {_kind(item)}")
        for k, value in enumerate(item):
            # bool is an int subclass; true/false are not coordinates.
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise UserError(f"{path}: landmark {i} has a {_kind(value)}, not a number")
            if not math.isfinite(value):
                raise UserError(f"{path}: landmark {i} has a non-finite value")
            out[i, k] = float(value)
    return out


def _kind(value: object) -> str:
    """What a JSON value is, in words, without its content."""
    if isinstance(value, list):
        return f"list of {len(value)}"
    names = {bool: "boolean", int: "number", float: "number", str: "string", dict: "table"}
    return names.get(type(value), "null" if value is None else type(value).__name__)


def _parse_text(path: Path, text: str) -> np.ndarray:
    rows: list[tuple[int, list[str]]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if fields:
            rows.append((lineno, fields))
    if not rows:
        raise UserError(f"{path}: empty landmark file; {_EXPECTED}")
    out = np.empty((len(rows), 2), dtype=np.float64)
    for i, (lineno, fields) in enumerate(rows):
        values = []
        for field in fields if len(fields) == 2 else ():
            try:
                values.append(float(field))
            except ValueError:
                break
        if len(values) != 2:  # the first line that is not 'x y': what the file is not
            raise UserError(
                f"{path}: line {lineno} (landmark {i}) is not two numbers 'x y'; "
                f"not a landmark file ({_EXPECTED})"
            )
        if not all(math.isfinite(v) for v in values):
            raise UserError(f"{path}: line {lineno} (landmark {i}) has a non-finite value")
        out[i] = values
    _check_count(path, len(rows))
    return out


def load_landmarks(path: str | os.PathLike[str]) -> np.ndarray:
    """Read 68 landmarks from a JSON or CK+ text file.

    The format is picked from the content, not the extension: a file whose first
    non-blank character is ``{`` or ``[`` is JSON (``{"landmarks": [[x, y], ...]}``),
    anything else is the CK+ text format (68 lines of two whitespace-separated floats,
    e.g. ``   1.2345678e+02   2.3456789e+02``). Coordinates are taken as elasticgl
    pixel coordinates (x right, y down, pixel centres at +0.5).

    Returns
    -------
    (68, 2) float64 array, pixels.

    Raises
    ------
    UserError
        Missing or unreadable file, invalid JSON (with its line), no ``landmarks`` key,
        a count other than 68, a non-numeric or non-finite value (naming the index).
    """
    path = Path(path)
    raw = read_bytes(path, what="landmark file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise UserError(
            f"{path}: not a text file; expected JSON or {N_LANDMARKS} lines of 'x y'"
        ) from None
    if text.lstrip().startswith(("{", "[")):
        return _parse_json(path, text)
    return _parse_text(path, text)


def save_landmarks(
    path: str | os.PathLike[str],
    points: np.ndarray,
    *,
    image: str | None = None,
    source: str | None = None,
) -> None:
    """Write 68 landmarks as JSON (``{"image": ..., "source": ..., "landmarks": [...]}``).

    The file is written atomically. ``image`` (the image's file name) and ``source``
    (how the points were made) are optional informative fields.
    """
    pts = _as_points(points)
    if not np.all(np.isfinite(pts)):
        raise ValueError("landmarks must be finite")
    header: dict[str, str] = {}
    if image is not None:
        header["image"] = str(image)
    if source is not None:
        header["source"] = str(source)
    lines = ["{"]
    lines += [f"  {json.dumps(key)}: {json.dumps(value)}," for key, value in header.items()]
    lines.append('  "landmarks": [')
    rows = [f"    [{float(x)!r}, {float(y)!r}]" for x, y in pts]
    lines.append(",\n".join(rows))
    lines.append("  ]")
    lines.append("}")
    text = "\n".join(lines) + "\n"
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


# --------------------------------------------------------------------------- detection


def model_file(name: str) -> Path | None:
    """Where the ``face_recognition_models`` package keeps the model file ``name``, or None.

    The package is located with `importlib.util.find_spec`, never imported (its
    ``__init__`` imports ``pkg_resources``, which recent setuptools lacks).
    """
    try:
        spec = importlib.util.find_spec("face_recognition_models")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        candidate = Path(folder) / "models" / name
        if candidate.is_file():
            return candidate
    return None


def predictor_path() -> Path | None:
    """Where the ``face_recognition_models`` 68-point predictor is, or None."""
    return model_file(PREDICTOR_FILE)


def detector_available() -> bool:
    """True when dlib and the 68-point model are installed (detection will work)."""
    return importlib.util.find_spec("dlib") is not None and predictor_path() is not None


def _load_models(hint: str = LANDMARKS_HINT) -> tuple[Any, Any]:
    """The (cached) dlib frontal face detector and 68-point shape predictor."""
    try:
        import dlib
    except ImportError:
        raise UserError(f"landmark detection needs dlib: {_install_hint(hint)}") from None
    model = predictor_path()
    if model is None:
        raise UserError(
            f"landmark detection needs the face_recognition_models 68-point model "
            f"({PREDICTOR_FILE}): {_install_hint(hint)}"
        )
    key = str(model)
    cached = _MODEL_CACHE.get(key)
    if cached is None:
        try:
            cached = (dlib.get_frontal_face_detector(), dlib.shape_predictor(key))
        except RuntimeError as exc:
            raise UserError(f"{model}: cannot load the landmark model ({exc})") from None
        _MODEL_CACHE[key] = cached
    return cached


#: Photos up to this many pixels are searched for faces at full size (the sample and most
#: camera photos); larger ones on a reduced copy of DETECT_PIXELS (bench/landmarks_memory.py).
DETECT_FULL_PIXELS = 16_000_000
#: The size of that reduced copy, in pixels: a face a tenth of the photo's width is still
#: 200 px wide there, well above the detector's 40-px minimum.
DETECT_PIXELS = 4_000_000


def _check_detector_image(image: np.ndarray) -> np.ndarray:
    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] not in (3, 4):
        raise ValueError(f"image must be uint8 (H, W, 3|4), not {array.dtype} {array.shape}")
    return np.ascontiguousarray(array[:, :, :3])


def _search_copy(rgb: np.ndarray) -> np.ndarray:
    """The image the face detector searches: ``rgb`` itself, or for a photo of more than
    :data:`DETECT_FULL_PIXELS` a copy reduced to :data:`DETECT_PIXELS` (the detector's
    pyramid, one upsampling, is 4x the pixels: memory would grow with the photo)."""
    height, width = rgb.shape[:2]
    if height * width <= DETECT_FULL_PIXELS:
        return rgb
    from PIL import Image

    factor = math.sqrt(DETECT_PIXELS / (height * width))
    size = (max(1, round(width * factor)), max(1, round(height * factor)))
    return np.asarray(Image.fromarray(rgb).resize(size, Image.Resampling.BOX))


def _no_face(hint: str) -> UserError:
    return UserError(f"no face found in the image; give the 68 points with {hint}")


def _check_face_index(face: int, count: int | None = None) -> None:
    """UserError unless ``face`` is 0 or more and, given ``count``, picks one of that many
    faces (largest first)."""
    if face < 0:
        raise UserError(f"--face {face}: must be 0 (the largest face) or more")
    if count is not None and face >= count:
        found = f"{count} face" + ("" if count == 1 else "s")
        raise UserError(f"--face {face}: only {found} found (use 0 to {count - 1})")


def _find_faces(rgb: np.ndarray, hint: str) -> tuple[Any, list[Any]]:
    """(predictor, face boxes largest first; none when dlib finds no face)."""
    detector, predictor = _load_models(hint)
    rects, scores, _kinds = detector.run(rgb, 1, 0)
    # Largest box first (the subject of a portrait, the nearest face of a group); the
    # detector's score breaks ties.
    order = sorted(
        range(len(rects)), key=lambda k: (-rects[k].width() * rects[k].height(), -scores[k])
    )
    return predictor, [rects[k] for k in order]


def _predict(predictor: Any, rgb: np.ndarray, searched: np.ndarray, rect: Any) -> np.ndarray:
    """The 68 points of the face in box ``rect`` of ``searched`` (``rgb`` or its reduced
    copy), placed by the shape predictor at ``rgb``'s full size."""
    offset = (0, 0)
    if searched is rgb:
        shape = predictor(rgb, rect)
    else:
        import dlib

        # the face box at full size, and a crop of the photo around it (one box each side)
        height, width = rgb.shape[:2]
        sx, sy = width / searched.shape[1], height / searched.shape[0]
        left, top = rect.left() * sx, rect.top() * sy
        right, bottom = (rect.right() + 1) * sx - 1, (rect.bottom() + 1) * sy - 1
        pad_x, pad_y = right - left, bottom - top
        x0, y0 = max(0, int(left - pad_x)), max(0, int(top - pad_y))
        x1, y1 = min(width, int(right + pad_x) + 1), min(height, int(bottom + pad_y) + 1)
        crop = np.ascontiguousarray(rgb[y0:y1, x0:x1])
        box = dlib.rectangle(
            round(left) - x0, round(top) - y0, round(right) - x0, round(bottom) - y0
        )
        shape = predictor(crop, box)
        offset = (x0, y0)
    if shape.num_parts != N_LANDMARKS:
        raise UserError(f"the landmark model gave {shape.num_parts} points, not {N_LANDMARKS}")
    pts = np.array([[shape.part(i).x, shape.part(i).y] for i in range(N_LANDMARKS)], float)
    return pts + np.array(offset, float) + 0.5


def faces_note(count: int, face: int) -> str:
    """The one-line note when several faces were found: which one is used, how to pick."""
    which = f"face {face}" + (" (largest)" if face == 0 else "")
    return (
        f"found {count} faces, using {which}; --face K picks another "
        f"(0 to {count - 1}, largest first) and --face all renders every one"
    )


def detect_landmarks(
    image: np.ndarray,
    *,
    face: int = 0,
    hint: str = LANDMARKS_HINT,
    notes: list[str] | None = None,
) -> np.ndarray:
    """Detect the 68 landmarks of a face with dlib.

    Faces are found with dlib's frontal face detector (one upsampling) and ordered by the
    size of their box, largest first (ties: by detection score); ``face`` picks one
    (0: the largest). A photo of more than :data:`DETECT_FULL_PIXELS` is searched on a
    copy reduced to :data:`DETECT_PIXELS`, so memory does not grow with the photo's size;
    the shape predictor then places the points at full size, on a crop around the face.

    Parameters
    ----------
    image : uint8 (H, W, 3) or (H, W, 4) array (alpha is ignored)
    face : index of the face, largest first
    hint : the option that gives the points by hand, named in the errors
    notes : if given, :func:`faces_note` is appended to it when several faces are found

    Returns
    -------
    (68, 2) float64 array in elasticgl pixel coordinates (dlib's integer pixel
    indices + 0.5).

    Raises
    ------
    UserError
        dlib or its model is not installed, no face was found, ``face`` is out of range.
    """
    rgb = _check_detector_image(image)
    _check_face_index(face)
    searched = _search_copy(rgb)
    predictor, rects = _find_faces(searched, hint)
    if not rects:
        raise _no_face(hint)
    _check_face_index(face, len(rects))
    if notes is not None and len(rects) > 1:
        notes.append(faces_note(len(rects), face))
    return _predict(predictor, rgb, searched, rects[face])


def _faces_found(rgb: np.ndarray, hint: str) -> list[tuple[np.ndarray, Any]]:
    """Every face's points and detector box, largest first; [] where dlib finds none."""
    searched = _search_copy(rgb)
    predictor, rects = _find_faces(searched, hint)
    return [(_predict(predictor, rgb, searched, rect), rect) for rect in rects]


def _box(rect: Any) -> tuple[int, int, int, int]:
    return (rect.left(), rect.top(), rect.right(), rect.bottom())


@dataclass(frozen=True)
class FaceBox:
    """Where dlib's face detector found a face in an image and in its mirror image.

    The boxes are dlib's (left, top, right, bottom), in the pixels of the copy the detector
    searched (the image itself, or its reduced copy for a large photo); ``shape`` is the
    image's (height, width). :func:`detect_landmarks_mirrored` fills one in through its
    ``boxes`` argument and takes one back as ``fallback``.
    """

    shape: tuple[int, int]
    direct: tuple[int, int, int, int] | None
    mirrored: tuple[int, int, int, int] | None


def _in_box(rgb: np.ndarray, box: tuple[int, int, int, int], hint: str) -> np.ndarray:
    """The shape predictor's 68 points in a given detector box of ``rgb``."""
    import dlib

    _detector, predictor = _load_models(hint)
    return _predict(predictor, rgb, _search_copy(rgb), dlib.rectangle(*box))


def detect_landmarks_mirrored(
    image: np.ndarray,
    *,
    face: int = 0,
    hint: str = LANDMARKS_HINT,
    boxes: list[FaceBox] | None = None,
    fallback: FaceBox | None = None,
    notes: list[str] | None = None,
) -> np.ndarray:
    """The mean of :func:`detect_landmarks` on the image and on its mirror image.

    For measuring (``elasticgl check``): the shape predictor's points are whole pixels and
    move by a few pixels with the detector's face box, which is not mirror-symmetric.
    The mirror image's points, mapped back with :func:`mirror_landmarks`, are averaged
    with the direct ones, so the measure is the same for a photo and its mirror image
    (up to the twins swapping sides) and its error falls: over every preset on the
    development and bundled faces, 10 % less distance to the warp's own landmarks
    (``bench/detector.py``).

    ``face`` counts the faces of the image itself (largest first); its twin in the mirror
    image is the mirrored face nearest to it (the two orders may differ). Where the
    mirror image shows no such face, or the image itself none at all (a face turned to
    the frontal detector's limit), the one view's points are returned.

    A render is its photo warped, so its face lies where the photo's did: with
    ``fallback`` (the photo's :class:`FaceBox`, from ``boxes``) an image of the same size in
    which the detector finds no face in either view is measured in the photo's boxes (the
    shape predictor placed there, both views averaged), and ``notes`` gets a line saying so.
    A strong expression (brows high, mouth open) can hide a face from the frontal detector
    that the shape predictor still follows.

    Parameters and errors are those of :func:`detect_landmarks`, and:

    boxes : if given, the :class:`FaceBox` of the face returned is appended to it
    fallback : the boxes to measure in when no face is found (see above)
    notes : if given, the fallback's note is appended to it
    """
    from elasticgl.face.frame import interocular_distance

    rgb = _check_detector_image(image)
    _check_face_index(face)
    width = rgb.shape[1]
    flipped = np.ascontiguousarray(rgb[:, ::-1])
    direct = _faces_found(rgb, hint)
    mirrored = [(mirror_landmarks(p, width), r) for p, r in _faces_found(flipped, hint)]
    shape = (rgb.shape[0], rgb.shape[1])
    if not direct and not mirrored and fallback is not None and fallback.shape == shape:
        views = []
        if fallback.direct is not None:
            views.append(_in_box(rgb, fallback.direct, hint))
        if fallback.mirrored is not None:
            views.append(mirror_landmarks(_in_box(flipped, fallback.mirrored, hint), width))
        if views:
            if notes is not None:
                notes.append(
                    "the face detector found no face; the landmarks are placed in the "
                    "face box of the photo it was rendered from"
                )
            if boxes is not None:
                boxes.append(fallback)
            return np.mean(views, axis=0)
    faces = direct or mirrored
    if not faces:
        raise _no_face(hint)
    _check_face_index(face, len(faces))
    chosen, rect = faces[face]
    twin: tuple[np.ndarray, Any] | None = None
    if direct:
        iod = interocular_distance(chosen)

        def apart(found: tuple[np.ndarray, Any]) -> float:
            return float(np.linalg.norm(found[0] - chosen, axis=1).mean())

        twins = [m for m in mirrored if apart(m) < 0.5 * iod]
        twin = min(twins, key=apart) if twins else None
    if boxes is not None:
        if direct:
            boxes.append(FaceBox(shape, _box(rect), None if twin is None else _box(twin[1])))
        else:
            boxes.append(FaceBox(shape, None, _box(rect)))
    return chosen if twin is None else (chosen + twin[0]) / 2


def detect_faces(image: np.ndarray, *, hint: str = LANDMARKS_HINT) -> list[np.ndarray]:
    """The 68 landmarks of every face dlib finds, largest face first (as `detect_landmarks`).

    Returns
    -------
    list of (68, 2) float64 arrays, pixels; never empty (no face is a UserError).
    """
    faces = _faces_found(_check_detector_image(image), hint)
    if not faces:
        raise _no_face(hint)
    return [points for points, _rect in faces]


# --------------------------------------------------------------------------- bundled faces


def bundled_faces() -> dict[str, tuple[Path, Path]]:
    """The bundled sample faces: name -> (image path, landmark path)."""
    root = data_dir()
    return {name: (root / img, root / pts) for name, (img, pts) in _BUNDLED.items()}


def sample_landmarks(name: str) -> np.ndarray:
    """The bundled landmarks of sample face ``name`` ("hopper" or "astronaut")."""
    faces = bundled_faces()
    if name not in faces:
        raise UserError(f"unknown sample face {name!r} (available: {', '.join(faces)})")
    return load_landmarks(faces[name][1])


def _bundled_landmark_file(image_path: str | os.PathLike[str]) -> Path | None:
    try:
        resolved = Path(image_path).resolve()
    except OSError:
        return None
    for img, pts in bundled_faces().values():
        if img.resolve() == resolved:
            return pts
    return None


# --------------------------------------------------------------------------- overlays

_GROUP_COLOURS: dict[str, tuple[int, int, int]] = {
    "jaw": (255, 214, 0),
    "right_brow": (255, 120, 0),
    "left_brow": (255, 120, 0),
    "nose": (0, 220, 255),
    "right_eye": (40, 255, 80),
    "left_eye": (40, 255, 80),
    "mouth_outer": (255, 40, 90),
    "mouth_inner": (230, 80, 255),
}


def draw_landmarks(image: np.ndarray, points: np.ndarray, *, numbers: bool = True) -> np.ndarray:
    """Draw landmarks on a copy of ``image``: filled dots coloured per group, indices.

    Parameters
    ----------
    image : uint8 (H, W, 3) or (H, W, 4); alpha is dropped
    points : (N, 2) pixels (usually the 68 landmarks)
    numbers : write each point's index beside it

    Returns
    -------
    uint8 (H, W, 3) RGB array.
    """
    from PIL import Image, ImageDraw, ImageFont

    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] not in (3, 4):
        raise ValueError(f"image must be uint8 (H, W, 3|4), not {array.dtype} {array.shape}")
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    canvas = Image.fromarray(np.ascontiguousarray(array[:, :, :3]), "RGB")
    draw = ImageDraw.Draw(canvas)
    # Sizes follow the face (the points' extent), not the image, so that a small face in
    # a large photo stays readable.
    finite = pts[np.all(np.isfinite(pts), axis=1)]
    extent = float(np.ptp(finite, axis=0).max()) if len(finite) > 1 else min(canvas.size)
    extent = min(max(extent, 40.0), float(max(canvas.size)))
    radius = max(1.2, extent / 130.0)
    font_size = max(7, round(extent / 24.0))
    try:
        font: Any = ImageFont.load_default(size=font_size)
    except TypeError:  # Pillow < 10.1: bitmap font only
        font = ImageFont.load_default()
    colour_of = {i: _GROUP_COLOURS[g] for g, idx in GROUPS.items() for i in idx}
    for i, (x, y) in enumerate(pts):
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        colour = colour_of.get(i, (255, 255, 255))
        # Pillow puts pixel (i, j)'s centre at integer (i, j); elasticgl at (i + .5, j + .5).
        cx, cy = x - 0.5, y - 0.5
        draw.ellipse(
            (cx - radius, cy - radius, cx + radius, cy + radius),
            fill=colour,
            outline=(0, 0, 0),
        )
        if numbers:
            draw.text(
                (cx + radius + 1, cy - radius - font_size * 0.5),
                str(i),
                fill=colour,
                font=font,
                stroke_width=1,
                stroke_fill=(0, 0, 0),
            )
    return np.asarray(canvas, dtype=np.uint8).copy()


# --------------------------------------------------------------------------- CLI glue


def _check_inside(path: Path, points: np.ndarray, width: int, height: int) -> None:
    margin_x, margin_y = 0.25 * width, 0.25 * height
    for i, (x, y) in enumerate(points):
        if not (-margin_x <= x <= width + margin_x and -margin_y <= y <= height + margin_y):
            raise UserError(
                f"{path}: landmark {i} at ({x:g}, {y:g}) is outside the {width}x{height} "
                "image; are these the landmarks of another image?"
            )


def _landmarks_and_source(
    image_path: str | os.PathLike[str] | None,
    image: np.ndarray,
    *,
    landmarks: str | os.PathLike[str] | None,
    face: int,
    hint: str = LANDMARKS_HINT,
    notes: list[str] | None = None,
) -> tuple[np.ndarray, str]:
    height, width = np.asarray(image).shape[:2]
    if landmarks is not None:
        path = Path(landmarks)
        pts = load_landmarks(path)
        _check_inside(path, pts, width, height)
        return pts, f"file {path.name}"
    if image_path is not None:
        bundled = _bundled_landmark_file(image_path)
        if bundled is not None:
            return load_landmarks(bundled), f"bundled {bundled.name}"
    if notes is None and hint == LANDMARKS_HINT:
        return detect_landmarks(image, face=face), DLIB_SOURCE
    return detect_landmarks(image, face=face, hint=hint, notes=notes), DLIB_SOURCE


def landmarks_for_image(
    image_path: str | os.PathLike[str] | None,
    image: np.ndarray,
    *,
    landmarks: str | os.PathLike[str] | None = None,
    face: int = 0,
    hint: str = LANDMARKS_HINT,
    notes: list[str] | None = None,
) -> np.ndarray:
    """The 68 landmarks for ``image``, from the best source available.

    1. ``landmarks`` (a JSON or CK+ file) when given; its points must lie within the
       image, give or take 25% of its size.
    2. The bundled landmark file, when ``image_path`` is one of the bundled faces.
    3. `detect_landmarks` (needs the ``elasticgl[landmarks]`` extra), face ``face`` (0:
       the largest); ``hint`` names the option that gives the points by hand in its
       errors, and ``notes`` (a list) gets :func:`faces_note` when several faces are found.

    Returns
    -------
    (68, 2) float64 array, pixels.
    """
    pts, _source = _landmarks_and_source(
        image_path, image, landmarks=landmarks, face=face, hint=hint, notes=notes
    )
    return pts


def faces_for_image(
    image_path: str | os.PathLike[str] | None,
    image: np.ndarray,
    *,
    landmarks: str | os.PathLike[str] | None = None,
    hint: str = LANDMARKS_HINT,
) -> list[np.ndarray]:
    """Every face's 68 landmarks for ``image`` (``--face all``), largest first.

    A ``landmarks`` file or a bundled face's file gives its one face; otherwise every face
    that `detect_faces` finds.

    Returns
    -------
    list of (68, 2) float64 arrays, pixels.
    """
    if landmarks is not None or (
        image_path is not None and _bundled_landmark_file(image_path) is not None
    ):
        return [landmarks_for_image(image_path, image, landmarks=landmarks, hint=hint)]
    return detect_faces(image, hint=hint)


def landmarks_command(
    image_path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    overlay: str | os.PathLike[str] | None = None,
    face: int = 0,
    landmarks: str | os.PathLike[str] | None = None,
    notes: list[str] | None = None,
) -> None:
    """``elasticgl landmarks IMAGE -o POINTS.json [--overlay OUT.png]``.

    Reads ``image_path``, gets its landmarks (`landmarks_for_image`), writes them as JSON
    to ``output`` and, with ``overlay``, a PNG/JPEG of the image with the points drawn.
    ``notes`` (a list) gets the `faces_note` when several faces are found.
    """
    image_path = Path(image_path)
    check_not_input(output, image_path, landmarks)
    if overlay is not None:
        overlay = Path(overlay)
        if overlay.suffix.lower() not in WRITE_FORMATS:
            allowed = ", ".join(sorted(WRITE_FORMATS))
            raise UserError(
                f"{overlay}: unknown overlay extension '{overlay.suffix}' (allowed: {allowed})"
            )
        check_output(overlay)
        check_not_input(overlay, image_path, landmarks)
        if Path(output).resolve() == overlay.resolve():
            raise UserError(f"{overlay}: the overlay and the points file must differ")
    check_output(output, allowed=(".json",))  # every output is checked before the first write
    image = read_image(image_path)
    pts, source = _landmarks_and_source(
        image_path, image, landmarks=landmarks, face=face, notes=notes
    )
    save_landmarks(output, pts, image=image_path.name, source=source)
    if overlay is not None:
        write_image(overlay, draw_landmarks(image, pts))

"""Are two photos of one person? dlib's face-recognition model, for ``elasticgl fit``.

A fit between two *different* people reads their difference in face shape as expression
(docs/fit.md). :func:`face_distance` compares the two faces with dlib's ResNet
face-recognition model (``dlib_face_recognition_resnet_model_v1.dat``, shipped in
``face_recognition_models``: the ``landmarks`` extra). Each face is aligned by its 68
landmarks into dlib's 150 x 150 face chip and mapped to a 128-number descriptor; the
Euclidean distance between two descriptors is below :data:`SAME_PERSON_DISTANCE` (0.6, the
model's own threshold) for photos of one person.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np

from elasticgl.errors import UserError
from elasticgl.face.landmarks import N_LANDMARKS, model_file

#: The face-recognition model file inside ``face_recognition_models/models``.
RECOGNITION_MODEL = "dlib_face_recognition_resnet_model_v1.dat"
#: Descriptor distances above this mean two different people (dlib's threshold).
SAME_PERSON_DISTANCE = 0.6

_CACHE: dict[str, Any] = {}


def recognition_model_path() -> Path | None:
    """Where the face-recognition model is, or None (the package is found, never imported)."""
    return model_file(RECOGNITION_MODEL)


def recognition_available() -> bool:
    """True when dlib and the face-recognition model are installed."""
    return importlib.util.find_spec("dlib") is not None and recognition_model_path() is not None


def _model() -> Any:
    import dlib

    path = recognition_model_path()
    if path is None:
        raise UserError(
            f"the same-person check needs {RECOGNITION_MODEL} (face_recognition_models)"
        )
    key = str(path)
    if key not in _CACHE:
        try:
            _CACHE[key] = dlib.face_recognition_model_v1(key)
        except RuntimeError as exc:
            raise UserError(f"{path}: cannot load the face-recognition model ({exc})") from None
    return _CACHE[key]


def face_descriptor(image: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """The 128-number descriptor of the face with these 68 landmarks.

    Parameters
    ----------
    image : uint8 (H, W, 3|4)
    landmarks : (68, 2) pixels (elasticgl coordinates: pixel centres at +0.5)

    Returns
    -------
    (128,) float64 array.
    """
    import dlib

    pts = np.asarray(landmarks, dtype=np.float64)
    if pts.shape != (N_LANDMARKS, 2):
        raise ValueError(f"landmarks must have shape ({N_LANDMARKS}, 2), not {pts.shape}")
    ij = np.round(pts - 0.5).astype(int)  # dlib's integer pixel indices
    left, top = ij.min(axis=0)
    right, bottom = ij.max(axis=0)
    shape = dlib.full_object_detection(
        dlib.rectangle(int(left), int(top), int(right), int(bottom)),
        [dlib.point(int(x), int(y)) for x, y in ij],
    )
    rgb = np.ascontiguousarray(np.asarray(image)[:, :, :3])
    return np.array(_model().compute_face_descriptor(rgb, shape), dtype=np.float64)


def face_distance(
    image_a: np.ndarray, landmarks_a: np.ndarray, image_b: np.ndarray, landmarks_b: np.ndarray
) -> float:
    """The descriptor distance between two faces (< :data:`SAME_PERSON_DISTANCE`: one person)."""
    a = face_descriptor(image_a, landmarks_a)
    b = face_descriptor(image_b, landmarks_b)
    return float(np.linalg.norm(a - b))


def same_person_warning(
    name_a: str,
    image_a: np.ndarray,
    landmarks_a: np.ndarray,
    name_b: str,
    image_b: np.ndarray,
    landmarks_b: np.ndarray,
) -> str | None:
    """``elasticgl fit``'s one-line warning when two photos look like two people, else None.

    Without dlib or the model the check cannot run and says so (a line that starts with
    ``same-person check skipped``).
    """
    if not recognition_available():
        return "same-person check skipped: it needs pip install 'elasticgl[landmarks]'"
    distance = face_distance(image_a, landmarks_a, image_b, landmarks_b)
    if distance <= SAME_PERSON_DISTANCE:
        return None
    return (
        f"{name_a} and {name_b} look like two different people (face distance "
        f"{distance:.2f} > {SAME_PERSON_DISTANCE}): the preset will carry their identity "
        "differences as expression (--force silences this)"
    )

"""Regenerate the README's grid of expression presets: `python docs/make_presets_grid.py`.

docs/images/presets_grid.jpg: the eight bundled presets (neutral, happy, sad, surprise,
anger, fear, disgust, contempt) at intensity 1 on the two bundled faces (hopper.jpg, astronaut.png,
with their bundled landmarks) and two test photographs (tests/data, long side 384 px:
king_neutral.jpg, an old photograph in the public domain, and obama3_neutral.jpg, US
government, public domain; landmarks detected with dlib), face crops of equal size,
labelled. Each render is what
``elasticgl render FACE --preset NAME`` writes: the warp, plus the preset's detail pass
where it has one (happy on hopper takes the astronaut's smile detail; on the astronaut
herself it is skipped, since the detail photo is the image itself).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from elasticgl import Renderer, render
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.frame import canonical_to_image
from elasticgl.io.images import read_image, write_image
from elasticgl.face.landmarks import bundled_faces, detect_landmarks, load_landmarks

OUT = Path(__file__).resolve().parent / "images" / "presets_grid.jpg"
PRESETS = ("neutral", "happy", "sad", "surprise", "anger", "fear", "disgust", "contempt")
FACES = ("hopper", "astronaut", "king_neutral", "obama3_neutral")
ROOT = Path(__file__).resolve().parents[1]
#: Small copies of real portraits (tests/data/README.md gives their credits and licences).
TEST_FACES = ROOT / "tests" / "data"
#: Size of each face crop in the grid, pixels (width, height).
TILE = (180, 216)
#: The crop around a face, in IOD units of the canonical frame: x from -1.5 to 1.5, y from
#: -1.25 (above the brows, room for raised brows) to 2.35 (below the chin, room for a
#: dropped jaw), i.e. the aspect of TILE.
CROP_X, CROP_Y = (-1.5, 1.5), (-1.25, 2.35)


def _font(size: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def face_crop(image: np.ndarray, points: np.ndarray) -> Image.Image:
    """The face, upright and scaled to TILE: the canonical crop box mapped by the face frame."""
    frame = canonical_to_image(points)
    corners = np.array([[CROP_X[0], CROP_Y[0]], [CROP_X[1], CROP_Y[0]], [CROP_X[1], CROP_Y[1]]])
    (x0, y0), (x1, y1), (x2, y2) = frame.apply(corners)
    # PIL's affine transform maps output (u, v) to input (a u + b v + c, d u + e v + f).
    w, h = TILE
    coeffs = (
        (x1 - x0) / w,
        (x2 - x1) / h,
        x0,
        (y1 - y0) / w,
        (y2 - y1) / h,
        y0,
    )
    big = Image.fromarray(np.ascontiguousarray(image[..., :3]))
    # supersample, then reduce, so that downscaling does not alias
    factor = 4
    fine = big.transform(
        (w * factor, h * factor),
        Image.Transform.AFFINE,
        tuple(c / factor if k in (0, 1, 3, 4) else c for k, c in enumerate(coeffs)),
        resample=Image.Resampling.BICUBIC,
    )
    return fine.resize(TILE, Image.Resampling.LANCZOS)


def main() -> int:
    OUT.parent.mkdir(parents=True, exist_ok=True)
    label_h, side_w, gap = 26, 92, 4
    labels = {"king_neutral": "king", "obama3_neutral": "obama"}
    width = side_w + len(PRESETS) * (TILE[0] + gap)
    height = label_h + len(FACES) * (TILE[1] + gap)
    sheet = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    font = _font(17)
    for col, name in enumerate(PRESETS):
        x = side_w + col * (TILE[0] + gap) + TILE[0] // 2
        draw.text((x, label_h // 2), name, fill=(0, 0, 0), font=font, anchor="mm")
    status = 0
    faces = bundled_faces()
    with Renderer() as renderer:
        for row, face in enumerate(FACES):
            if face in faces:
                image_path, points_path = faces[face]
                image = read_image(image_path)
                points = load_landmarks(points_path)
            else:
                image_path = TEST_FACES / f"{face}.jpg"
                image = read_image(image_path)
                points = detect_landmarks(image)
            y = label_h + row * (TILE[1] + gap)
            draw.text(
                (side_w // 2, y + TILE[1] // 2),
                labels.get(face, face),
                fill=(0, 0, 0),
                font=font,
                anchor="mm",
            )
            for col, name in enumerate(PRESETS):
                # the request `elasticgl render FACE --preset NAME` builds, with its defaults
                built = build_expression(
                    ExpressionRequest(
                        presets=((name, 1.0),),
                        faces=(points,),
                        image_path=image_path,
                        mouth="auto",
                        creases=1.0,
                    ),
                    shape=image.shape,
                )
                report = built.fold_report
                if report.folds:
                    print(f"{name} on {face}: {report.describe(built.controls)}", file=sys.stderr)
                    status = 1
                result = render(image, built, renderer=renderer)
                layers = [n for n, on in (("detail", built.detail), ("mouth", built.mouth)) if on]
                print(f"{name} on {face}: {len(built.controls)} vectors, {layers or 'warp only'}")
                sheet.paste(face_crop(result, points), (side_w + col * (TILE[0] + gap), y))
    write_image(OUT, np.asarray(sheet), quality=90)  # JPEG: a PNG of four faces is > 1 MB
    print(OUT)
    return status


if __name__ == "__main__":
    sys.exit(main())

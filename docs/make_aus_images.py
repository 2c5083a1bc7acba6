"""Regenerate the pictures of docs/aus.md: `python docs/make_aus_images.py`.

docs/images/aus/auNN.jpg: for every action unit of the bundled library, the region it acts
on (brows, eyes, nose, mouth, chin) before and after the unit at intensity E, on the
obama3_neutral.jpg test photograph (tests/data, long side 384 px, US government, public
domain; landmarks detected with dlib), magnified 3x over the photo (eyes 4x, gaze 6x).
Each render is what ``elasticgl render FACE --au NN`` writes (the expression builder: the
face's fade, the crease layer at the command's default 1, and for 25, 26 and 27 the mouth
opening; units carry no detail).
"""

from __future__ import annotations

import sys
from pathlib import Path

from elasticgl import Renderer, render
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.action_units import UnitSpec, load_library
from elasticgl.face.frame import interocular_distance
from elasticgl.face.landmarks import detect_landmarks
from elasticgl.face.contact_sheet import face_crop, labelled_grid
from elasticgl.face.unit_expressions import compose
from elasticgl.io.images import read_image, write_image

ROOT = Path(__file__).resolve().parents[1]
FACE = ROOT / "tests" / "data" / "obama3_neutral.jpg"
OUT = Path(__file__).resolve().parent / "images" / "aus"
#: The crop of each region, canonical IOD ((x0, x1), (y0, y1)).
BOXES = {
    "brows": ((-1.1, 1.1), (-0.75, 0.3)),
    "eyes": ((-1.0, 1.0), (-0.45, 0.3)),
    "gaze": ((-0.95, 0.95), (-0.3, 0.25)),
    "nose": ((-0.7, 0.7), (0.1, 1.2)),
    "cheeks": ((-1.1, 1.1), (-0.3, 1.3)),
    "mouth": ((-0.8, 0.8), (0.45, 1.45)),
    "chin": ((-0.8, 0.8), (0.6, 1.9)),
    "jaw": ((-0.9, 0.9), (0.4, 2.0)),
}


#: How much each region is magnified over the photo (its face is about 50 px between the eyes).
ZOOM = {"gaze": 6.0, "eyes": 4.0}


def _box(region: str) -> tuple[tuple[float, float], tuple[float, float]]:
    return BOXES[region.split(",")[0].strip()]


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    library = load_library()
    image = read_image(FACE)
    points = detect_landmarks(image)
    iod = interocular_distance(points)
    status = 0
    with Renderer() as renderer:
        for unit in library:
            preset = compose([UnitSpec(unit.number)], library=library)
            request = ExpressionRequest(
                presets=((preset, 1.0),),
                faces=(points,),
                use_detail=False,
                image_path=FACE,
                creases=1.0,
            )
            expr = build_expression(request, shape=image.shape)
            report, sides = expr.fold_report, expr.mouth_folds
            if report.folds or (sides is not None and sides.folds):
                print(f"AU{unit.number}: folds", file=sys.stderr)
                status = 1
            result = render(image, expr, renderer=renderer)
            (x0, x1), (y0, y1) = _box(unit.region)
            # magnified over the photo (the box is (x1 - x0) IOD wide): more for small parts
            zoom = ZOOM.get(unit.region, 3.0)
            w = round(zoom * iod * (x1 - x0))
            h = round(w * (y1 - y0) / (x1 - x0))
            tiles = [
                ("before", face_crop(image, points, (w, h), box=_box(unit.region))),
                (f"AU{unit.number}", face_crop(result, points, (w, h), box=_box(unit.region))),
            ]
            path = OUT / f"au{unit.number}.jpg"
            write_image(path, labelled_grid(tiles, columns=2), quality=88)
            print(path.relative_to(ROOT))
    return status


if __name__ == "__main__":
    sys.exit(main())

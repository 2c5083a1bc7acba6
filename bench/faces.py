"""Every preset on every face: the manipulation check, the blotch figure, fold margins and a
contact sheet.

    python bench/faces.py [--out DIR] [--faces king,hopper,...] [--presets happy,sad,...]
                          [--zoom 2] [--image PHOTO ...] [--mouth auto] [--no-closed]

Faces: the photos given with ``--image`` (repeatable; default the test photographs
tests/data/*.jpg, 384 px on the long side) and the two
bundled faces (hopper, astronaut, with their landmark files). For each face and preset it
renders what ``elasticgl render FACE --preset NAME`` writes by default (landmarks detected
with dlib, bundled for the two sample faces; ``--mouth auto``, so the presets with a
``[mouth]`` table open the mouth, and ``--creases 1``) and prints:

- the ``elasticgl check`` verdict of that render (landmarks re-detected on the input and on
  the render) and the key changes in IOD: mean corner rise, mouth width, opening, mean inner
  and outer brow height, mean eye aperture, nose-to-lip distance;
- beside it, the verdict of the closed variant (``--mouth closed``, the same creases) for
  the presets whose mouth opens (the same verdict where nothing opens; ``--no-closed``
  skips it); ``--mouth MODE`` measures another mouth (``closed``: the closed variants only);
- the blotch figure of the detail pass, for presets that carry detail: the render with
  detail minus the render without (luma), blurred with a Gaussian of sigma = IOD / 8, its
  99th percentile of |.| inside the face box (the landmarks' bounding box), in grey levels
  of 255; and the fine-band change beside it (the RMS of the unblurred difference minus the
  blurred one inside the detail regions), which a wrinkle transfer should keep visible
  (both from ``elasticgl.face.detail.detail_change``);
- the fold margin: the first intensity, in steps of 0.1 from 1.1 up to 2.0, at which the
  warp folds (``>2.0``: none up to 2.0); intensity 1 must not fold;
- the crease figure (docs/method.md E7) of the regions that preset should fold: the
  fine-band energy across each region's folds, render over neutral
  (``elasticgl.face.creases.crease_figure``), without the crease layer and with it at
  ``--creases S`` (default 1, the render checked above), and the blotch figure of the crease
  layer itself (with creases against without).

It writes DIR/contact_sheet.png (faces x presets, labelled face crops) and, per face,
DIR/<face>_zoom.png (the same crops at --zoom times the size) and DIR/<face>_creases.png
(per preset, 3x crops of the nose, the brows, the forehead and an eye corner: the render
without creases beside the one with them; all faces' in DIR/creases_sheet.png) to judge
by eye, and DIR/check.json with every report. Needs the landmarks and bench extras (dlib, OpenCV).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from elasticgl import Renderer, find_folds
from elasticgl.expression import Expression, ExpressionRequest, build_expression
from elasticgl.face.creases import crease_figure
from elasticgl.face.detail import detail_change, rasterize_mask
from elasticgl.face.frame import canonical_to_image
from elasticgl.face.landmarks import (
    bundled_faces,
    detect_landmarks,
    detect_landmarks_mirrored,
    load_landmarks,
)
from elasticgl.face.measures import check_expression
from elasticgl.face.action_units import with_own_checks
from elasticgl.face.unit_measures import Warp
from elasticgl.face.presets import bundled_preset_names, load_preset
from elasticgl.io.images import read_image, write_image

ROOT = Path(__file__).resolve().parents[1]
#: The default photos besides the bundled faces: the small test copies (tests/data/README.md).
TEST_FACES = ROOT / "tests" / "data"
PRESETS = ("neutral", "happy", "sad", "surprise", "anger", "fear", "disgust", "contempt")
#: Face crop of the sheet (width, height), and its box in canonical IOD units.
TILE = (180, 216)
CROP_X, CROP_Y = (-1.5, 1.5), (-1.25, 2.35)
#: The crease crops: name -> (centre, half width, half height) in canonical IOD units.
CREASE_CROPS = {
    "nose": ((0.0, 0.3), 0.3, 0.3),
    "brows": ((0.0, -0.15), 0.45, 0.25),
    "forehead": ((0.0, -0.55), 0.6, 0.25),
    "eye corner": ((-0.75, 0.1), 0.22, 0.22),
}
#: The regions each preset should fold (crease_figure's labels), printed per row.
CREASE_KEYS = {
    "happy": ("eye corner", "nasolabial"),
    "sad": ("chin", "mouth corner"),
    "surprise": ("forehead",),
    "anger": ("glabella furrow", "nose root"),
    "fear": ("forehead", "glabella furrow"),
    "disgust": ("nose bridge", "nose side", "nose root"),
}


def faces(photos: list[Path] | None = None) -> dict[str, tuple[Path, np.ndarray]]:
    """name -> (image path, landmarks): ``photos`` (default tests/data/*.jpg; landmarks
    detected), then the bundled faces."""
    out: dict[str, tuple[Path, np.ndarray]] = {}
    for path in photos if photos is not None else sorted(TEST_FACES.glob("*.jpg")):
        out[path.stem] = (path, detect_landmarks(read_image(path)))
    for name, (image, points) in bundled_faces().items():
        out[name] = (image, load_landmarks(points))
    return out


def blotch_figure(
    with_detail: np.ndarray, without: np.ndarray, points: np.ndarray, regions
) -> tuple[float, float]:
    """(blotch, fine) in grey levels: ``elasticgl.face.detail.detail_change`` (the blotch
    figure over the face box; the fine-band RMS inside the detail regions)."""
    region = rasterize_mask(without.shape[:2], regions)
    change = detail_change(with_detail, without, points, region=region)
    return change.blotch, change.fine


def fold_margin(preset, points: np.ndarray, shape: tuple[int, int], image_path: Path) -> str:
    """The first intensity (steps of 0.1) that folds, as text; '1.0!' when 1 folds."""
    for k in range(10, 21):
        s = k / 10
        placed = preset.place(points, intensity=s, use_detail=False, image_path=image_path)
        if find_folds(placed.controls, shape, step=2.0).folds:
            return f"{s:.1f}" + ("!" if k == 10 else "")
    return ">2.0"


def face_crop(image: np.ndarray, points: np.ndarray, tile: tuple[int, int]) -> Image.Image:
    """The face, upright, scaled to ``tile``: the canonical crop box mapped by the frame."""
    frame = canonical_to_image(points)
    corners = np.array([[CROP_X[0], CROP_Y[0]], [CROP_X[1], CROP_Y[0]], [CROP_X[1], CROP_Y[1]]])
    (x0, y0), (x1, y1), (x2, y2) = frame.apply(corners)
    w, h = tile
    factor = 3
    coeffs = ((x1 - x0) / w, (x2 - x1) / h, x0, (y1 - y0) / w, (y2 - y1) / h, y0)
    fine = Image.fromarray(np.ascontiguousarray(image[..., :3])).transform(
        (w * factor, h * factor),
        Image.Transform.AFFINE,
        tuple(c / factor if k in (0, 1, 3, 4) else c for k, c in enumerate(coeffs)),
        resample=Image.Resampling.BICUBIC,
    )
    return fine.resize(tile, Image.Resampling.LANCZOS)


def crease_crops(image: np.ndarray, points: np.ndarray, zoom: int = 3) -> list[Image.Image]:
    """CREASE_CROPS of ``image``, each scaled ``zoom`` times."""
    frame = canonical_to_image(points)
    out = []
    for centre, half_w, half_h in CREASE_CROPS.values():
        cx, cy = frame.apply(np.array([centre]))[0]
        x0, x1 = int(max(cx - half_w * frame.s, 0)), int(cx + half_w * frame.s)
        y0, y1 = int(max(cy - half_h * frame.s, 0)), int(cy + half_h * frame.s)
        crop = Image.fromarray(np.ascontiguousarray(image[y0:y1, x0:x1, :3]))
        out.append(crop.resize((crop.width * zoom, crop.height * zoom), Image.Resampling.LANCZOS))
    return out


def crease_sheet(
    face: str, rows: list[tuple[str, list[Image.Image], list[Image.Image]]]
) -> Image.Image:
    """Per preset a row: each crease crop without creases, then with them."""
    gap, label_h = 6, 18
    widths = [a.width + b.width + 2 * gap for a, b in zip(rows[0][1], rows[0][2], strict=True)]
    height = sum(max(c.height for c in plain) + label_h for _, plain, _ in rows)
    out = Image.new("RGB", (sum(widths), height), (255, 255, 255))
    draw = ImageDraw.Draw(out)
    y = 0
    for preset, plain, creased in rows:
        names = ", ".join(f"{n}: without | with" for n in CREASE_CROPS)
        draw.text((2, y + 2), f"{face} {preset} ({names})", fill=(0, 0, 0))
        y += label_h
        x = 0
        for a, b, w in zip(plain, creased, widths, strict=True):
            out.paste(a, (x, y))
            out.paste(b, (x + a.width + 2, y))
            x += w
        y += max(c.height for c in plain)
    return out


def stacked(images: list[Image.Image]) -> Image.Image:
    """``images`` one below the other on white (the faces' crease sheets in one)."""
    out = Image.new(
        "RGB", (max(i.width for i in images), sum(i.height for i in images)), (255, 255, 255)
    )
    y = 0
    for image in images:
        out.paste(image, (0, y))
        y += image.height
    return out


def sheet(rows: list[tuple[str, list[Image.Image]]], presets: list[str], tile) -> Image.Image:
    """A labelled grid: one row per face, one column per preset."""
    label_h, side_w, gap = 24, 150, 3
    width = side_w + len(presets) * (tile[0] + gap)
    height = label_h + len(rows) * (tile[1] + gap)
    out = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(out)
    try:
        font = ImageFont.load_default(size=15)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    for col, name in enumerate(presets):
        x = side_w + col * (tile[0] + gap) + tile[0] // 2
        draw.text((x, label_h // 2), name, fill=(0, 0, 0), font=font, anchor="mm")
    for row, (face, crops) in enumerate(rows):
        y = label_h + row * (tile[1] + gap)
        draw.text((6, y + tile[1] // 2), face, fill=(0, 0, 0), font=font, anchor="lm")
        for col, crop in enumerate(crops):
            out.paste(crop, (side_w + col * (tile[0] + gap), y))
    return out


def expression(
    name: str, image: np.ndarray, points: np.ndarray, image_path: Path, mouth: str, creases: float
) -> Expression:
    """The expression ``elasticgl render IMAGE --preset NAME --mouth MOUTH --creases S``
    builds on the face ``points`` (the command's defaults otherwise)."""
    request = ExpressionRequest(
        presets=((name, 1.0),),
        faces=(points,),
        image_path=image_path,
        mouth=mouth,
        creases=creases,
    )
    return build_expression(request, shape=image.shape)


def render_expression(
    renderer, image: np.ndarray, expr: Expression, *, creases: bool = True
) -> np.ndarray:  # type: ignore[no-untyped-def]
    """What the command line renders for ``expr`` (without the crease layer: ``creases``
    False)."""
    return renderer.render(
        image,
        expr.controls,
        detail=expr.detail,
        mouth=expr.mouths,
        mobility=expr.mobility,
        creases=expr.creases if creases else None,
    )


def check_render(  # type: ignore[no-untyped-def]
    neutral_pts: np.ndarray, result: np.ndarray, boxes: list, preset, name: str, warp=None
):
    """``elasticgl check`` of ``result``: (report or None, "pass" / "FAIL", changes); with
    ``warp`` (points, controls, mobility) the lid units' own checks, as ``render --check``."""
    try:
        report = check_expression(
            neutral_pts,
            detect_landmarks_mirrored(result, fallback=boxes[0]),
            preset.check,
            preset=name,
        )
        if warp is not None:
            report = with_own_checks(report, preset, *warp)
    except Exception as exc:  # no face found on the render: a failure too
        return None, "FAIL", f"({exc})"
    return report, "pass" if report.passed else "FAIL", key_changes(report)


def key_changes(report) -> str:
    """The changes that say most about an expression, in IOD, one short line."""

    def ch(name: str) -> float:
        return report.row(name).change

    def pair(base: str) -> float:
        return (ch(f"{base}_right") + ch(f"{base}_left")) / 2

    return (
        f"rise {pair('mouth_corner_rise'):+.3f} width {ch('mouth_width'):+.3f} "
        f"open {ch('mouth_opening'):+.3f} brow-in {pair('brow_inner_height'):+.3f} "
        f"brow-out {pair('brow_outer_height'):+.3f} eye {pair('eye_aperture'):+.3f} "
        f"nose-lip {ch('nose_lip_distance'):+.3f}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("bench_faces"))
    parser.add_argument("--faces", help="comma-separated face names (default: all)")
    parser.add_argument("--presets", help="comma-separated presets (default: all)")
    parser.add_argument("--zoom", type=int, default=2, help="zoom of the per-face crops")
    parser.add_argument(
        "--image",
        type=Path,
        action="append",
        default=None,
        help="a photo besides the bundled faces (repeatable; default: tests/data/*.jpg)",
    )
    parser.add_argument("--no-margins", action="store_true", help="skip the fold margins")
    parser.add_argument(
        "--creases", type=float, default=1.0, help="crease strength (render's --creases)"
    )
    parser.add_argument(
        "--mouth",
        default="auto",
        help="render's --mouth for the checked render (default auto: presets open the mouth)",
    )
    parser.add_argument(
        "--no-closed",
        action="store_true",
        help="skip the closed-variant (--mouth closed) column of the presets that open",
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    presets = args.presets.split(",") if args.presets else list(PRESETS)
    unknown = set(presets) - set(bundled_preset_names())
    if unknown:
        parser.error(f"unknown presets: {', '.join(sorted(unknown))}")
    all_faces = faces(args.image)
    names = args.faces.split(",") if args.faces else list(all_faces)
    rows: list[tuple[str, list[Image.Image]]] = []
    crease_sheets: list[Image.Image] = []
    results: dict[str, dict] = {}
    failed = failed_closed = 0
    closed_column = not args.no_closed and args.mouth != "closed"
    closed_head = f" {'closed':<6}" if closed_column else ""
    print(
        f"{'face':<22} {'preset':<9} {'check':<5}{closed_head} {'fold':>5} {'blotch':>6} "
        f"{'fine':>5}  changes  | creases: region figure without -> with, crease blotch"
    )
    with Renderer() as renderer:
        for face in names:
            image_path, points = all_faces[face]
            image = read_image(image_path)
            boxes: list = []  # as `elasticgl check` measures: the render falls back to these
            neutral_pts = detect_landmarks_mirrored(image, boxes=boxes)
            crops, zoomed, crease_rows = [], [], []
            for name in presets:
                preset = load_preset(name)
                expr = expression(name, image, points, image_path, args.mouth, args.creases)
                plain = render_expression(renderer, image, expr, creases=False)
                creased = render_expression(renderer, image, expr) if expr.creases else plain
                blotch = fine = None
                if expr.detail is not None:
                    undetailed = renderer.render(
                        image, expr.controls, mouth=expr.mouth, mobility=expr.mobility
                    )
                    blotch, fine = blotch_figure(plain, undetailed, points, expr.detail.regions)
                warp = Warp(points, expr.controls, expr.mobility)
                report, verdict, changes = check_render(
                    neutral_pts, creased, boxes, preset, name, warp
                )
                data = None if report is None else report.to_dict()
                failed += verdict == "FAIL"
                closed_verdict, closed_data, closed_report = verdict, data, report
                if closed_column and expr.mouth is not None:  # the closed variant differs
                    shut = expression(name, image, points, image_path, "closed", args.creases)
                    closed_report, closed_verdict, _ = check_render(
                        neutral_pts,
                        render_expression(renderer, image, shut),
                        boxes,
                        preset,
                        name,
                        Warp(points, shut.controls, shut.mobility),
                    )
                    closed_data = None if closed_report is None else closed_report.to_dict()
                failed_closed += closed_verdict == "FAIL"
                margin = (
                    "-"
                    if args.no_margins
                    else fold_margin(preset, points, image.shape[:2], image_path)
                )
                b = "-" if blotch is None else f"{blotch:.1f}"
                f = "-" if fine is None else f"{fine:.1f}"
                without = crease_figure(plain, image, points)
                with_creases = crease_figure(creased, image, points)
                crease_blotch = detail_change(creased, plain, points).blotch
                figures = " ".join(
                    f"{key} {without[key]:.2f}->{with_creases[key]:.2f}"
                    for key in CREASE_KEYS.get(name, ())
                )
                closed_cell = f" {closed_verdict:<6}" if closed_column else ""
                print(
                    f"{face:<22} {name:<9} {verdict:<5}{closed_cell} {margin:>5} {b:>6} {f:>5}"
                    f"  {changes}  | {figures} blotch {crease_blotch:.1f}"
                )
                crease_rows.append(
                    (name, crease_crops(plain, points), crease_crops(creased, points))
                )
                for label, failing in (("", report), ("closed: ", closed_report)):
                    if failing is None or failing.passed or (label and failing is report):
                        continue
                    for row in failing.failures:
                        print(
                            f"{'':<22}   {label}needs {row.measure} {row.requirement.wanted}, "
                            f"got {row.change:+.3f}"
                        )
                for note in expr.notes:
                    if "detail skipped" not in note:
                        print(f"{'':<22}   note: {note[:110]}")
                results.setdefault(face, {})[name] = {
                    "mouth": args.mouth,
                    "opens": expr.mouth is not None,
                    "check": data,
                    "check_closed": closed_data if closed_column else None,
                    "fold_margin": margin,
                    "blotch": blotch,
                    "fine": fine,
                    "notes": list(expr.notes),
                    "creases": {
                        "strength": args.creases,
                        "without": without,
                        "with": with_creases,
                        "blotch": crease_blotch,
                    },
                }
                crops.append(face_crop(creased, points, TILE))
                zoomed.append(
                    face_crop(creased, points, (TILE[0] * args.zoom, TILE[1] * args.zoom))
                )
            rows.append((face, crops))
            creases_of_face = crease_sheet(face, crease_rows)
            crease_sheets.append(creases_of_face)
            write_image(args.out / f"{face}_creases.png", np.asarray(creases_of_face))
            write_image(
                args.out / f"{face}_zoom.png",
                np.asarray(
                    sheet([(face, zoomed)], presets, (TILE[0] * args.zoom, TILE[1] * args.zoom))
                ),
            )
            sys.stdout.flush()
    write_image(args.out / "contact_sheet.png", np.asarray(sheet(rows, presets, TILE)))
    write_image(args.out / "creases_sheet.png", np.asarray(stacked(crease_sheets)))
    (args.out / "check.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    total = len(names) * len(presets)
    closed = f" (--mouth closed: {total - failed_closed} of {total})" if closed_column else ""
    print(
        f"check (--mouth {args.mouth}): {total - failed} of {total} pass{closed}; "
        f"sheet in {args.out / 'contact_sheet.png'}"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

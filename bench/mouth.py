"""Lips that part: every face with every preset that opens the mouth, measured and shown.

    python bench/mouth.py [--image PHOTO ...] [--faces-dir DIR] [--presets happy,surprise]
                          [--intensity 1] [--mouth auto] [--out DIR]
                          [--recogniser-python PY] [--no-recognise]

Faces: each ``--image`` (default: the two bundled faces) and every .jpg/.png in
``--faces-dir``; presets: every bundled preset with a ``[mouth]`` table (docs/mouth.md: those
that open the mouth, and those that close an open start).
For each render it prints

  - gap     the inner lips' opening in IOD: the mean, over the pairs 61/67, 62/66 and
            63/65, of the lower point moved by the lower sheet minus the upper point moved
            by the upper sheet, along the mouth's normal (the model's own figure; below 0:
            the lips pressed together, the sheets overlapping)
  - jaw     how far the chin (landmark 8) moves down the face, IOD
  - det U/L the smallest Jacobian determinant of each sheet (the fold margin; <= 0 folds)
  - det     the one-sided fold check's smallest determinant of the vectors moving both
  - seen    the gap and jaw that dlib re-detects on the render (minus the input's), when the
            ``elasticgl[landmarks]`` extra is installed
  - reads   what bench/recognise.py's independent recogniser reads (the intended label's
            probability, its change against the neutral input, the top label), when its
            interpreter is found (docs/recogniser.md)
  - source  where the interior came from

and writes ``mouth_sheet.png`` (``--out``, default a temporary folder): one row per face,
the input's mouth and each render's, each cropped to 1.7 x 1.3 IOD around the mouth,
scaled so the IOD is 80 px, then magnified 3x (nearest neighbour: every pixel visible).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

PAIRS = ((61, 67), (62, 66), (63, 65))
MAGNIFY = 3


def opening_presets() -> list[str]:
    """The bundled presets that open the mouth (a ``[mouth]`` table)."""
    from elasticgl.face.presets import bundled_preset_names, load_preset

    return [n for n in bundled_preset_names() if load_preset(n).mouth is not None]


def model_figures(points, both, layer) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """(gap, jaw) in IOD from the sheets' forward maps at the input's landmarks."""
    from elasticgl.core.mouth import sheet

    seam = layer.seam
    n = np.array(seam.normal)
    upper = points[[a for a, _ in PAIRS]]
    lower = points[[b for _, b in PAIRS]]
    moved_u = upper + sheet(upper, both, layer, "upper")[0]
    moved_l = lower + sheet(lower, both, layer, "lower")[0]
    gap = float(((moved_l - moved_u) @ n).mean()) / seam.iod
    chin = points[8:9]
    jaw = float((sheet(chin, both, layer, "lower")[0] @ n)[0]) / seam.iod
    return gap, jaw


def seen_figures(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """(gap, jaw) change in IOD between two detections, the chin's measured from the eyes."""
    from elasticgl.face.frame import interocular_distance

    iod = interocular_distance(before)

    def gap(p: np.ndarray) -> float:
        return float(np.mean([np.linalg.norm(p[b] - p[a]) for a, b in PAIRS]))

    def chin(p: np.ndarray) -> float:
        eyes = (p[36:42].mean(axis=0) + p[42:48].mean(axis=0)) / 2
        return float(np.linalg.norm(p[8] - eyes))

    return (gap(after) - gap(before)) / iod, (chin(after) - chin(before)) / iod


def mouth_crop(image: np.ndarray, points: np.ndarray) -> Image.Image:
    """The mouth, 1.7 x 1.3 IOD, IOD scaled to 80 px, magnified MAGNIFY times (nearest)."""
    from elasticgl.face.frame import interocular_distance

    iod = interocular_distance(points)
    c = points[48:68].mean(axis=0)
    box = (c[0] - 0.85 * iod, c[1] - 0.55 * iod, c[0] + 0.85 * iod, c[1] + 0.75 * iod)
    crop = Image.fromarray(np.ascontiguousarray(image[..., :3])).crop(
        tuple(round(float(v)) for v in box)
    )
    size = (136, 104)  # 1.7 x 1.3 IOD at 80 px an IOD
    crop = crop.resize(size, Image.LANCZOS)
    return crop.resize((size[0] * MAGNIFY, size[1] * MAGNIFY), Image.NEAREST)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--image", type=Path, action="append", default=[], help="a face photo")
    parser.add_argument("--faces-dir", type=Path, help="add every .jpg/.png in this folder")
    parser.add_argument("--presets", help="comma-separated presets (default: those that open)")
    parser.add_argument("--intensity", type=float, default=1.0)
    parser.add_argument("--mouth", default="auto", help="auto, procedural, donor:NAME")
    parser.add_argument("--out", type=Path, help="where the sheet and renders go")
    parser.add_argument("--recogniser-python", help="the recogniser's interpreter")
    parser.add_argument("--no-recognise", action="store_true", help="skip the recogniser")
    args = parser.parse_args(argv)

    from recognise import (
        RecogniserError,
        face_images,
        intended_label,
        recogniser_python,
        run_worker,
    )

    from elasticgl import Renderer
    from elasticgl.core.folds import find_folds
    from elasticgl.core.mouth import find_side_folds
    from elasticgl.errors import FoldWarning
    from elasticgl.face import mouth as face_mouth
    from elasticgl.face.landmarks import detect_landmarks, detector_available, landmarks_for_image
    from elasticgl.face.presets import load_preset
    from elasticgl.io.images import read_image, write_image

    paths = face_images(args.image, args.faces_dir)
    presets = args.presets.split(",") if args.presets else opening_presets()
    out = args.out or Path(tempfile.mkdtemp(prefix="elasticgl-mouth-"))
    out.mkdir(parents=True, exist_ok=True)
    detect = detector_available()
    rows: list[list[Image.Image]] = []
    table: list[tuple[str, ...]] = []
    renders: list[tuple[str, str, Path, np.ndarray]] = []
    with Renderer() as renderer, warnings.catch_warnings():
        warnings.simplefilter("ignore", FoldWarning)
        for path in paths:
            image = read_image(path)[..., :3]
            pts = landmarks_for_image(path, image)
            seen_before = detect_landmarks(image) if detect else None
            row = [mouth_crop(image, pts)]
            for name in presets:
                preset = load_preset(name)
                placed = preset.place(pts, intensity=args.intensity, use_detail=False, mouth=True)
                both, layer = face_mouth.mouth_layer(
                    image,
                    pts,
                    placed.controls,
                    placed.sides,
                    placed.jaw,
                    mode=args.mouth,
                    close=placed.close,
                )
                result = renderer.render(image, both, mouth=layer)
                target = out / f"{path.stem}_{name}.png"
                write_image(target, result)
                renders.append((path.stem, name, target, pts))
                row.append(mouth_crop(result, pts))
                if layer is None:
                    table.append((path.stem, name, "closed"))
                    continue
                gap, jaw = model_figures(pts, both, layer)
                sides = find_side_folds(both, layer, image.shape[:2])
                plain = find_folds(both, image.shape[:2], step=2.0)
                seen = ""
                if seen_before is not None:
                    try:
                        sg, sj = seen_figures(seen_before, detect_landmarks(result))
                        seen = f"{sg:+.3f} {sj:+.3f}"
                    except ValueError:
                        seen = "no face"
                source = layer.interior.source if layer.interior is not None else "-"
                table.append(
                    (
                        path.stem,
                        name,
                        f"{gap:.3f}",
                        f"{jaw:.3f}",
                        f"{sides.upper:.2f}/{sides.lower:.2f}",
                        f"{plain.min_det:.2f}",
                        seen,
                        source,
                    )
                )
            rows.append(row)
    reads: dict[tuple[str, str], str] = {}
    if not args.no_recognise:
        try:
            python = recogniser_python(args.recogniser_python)
            neutral_items = [{"path": str(p), "box": None} for p in paths]
            _, neutral_reads = run_worker(python, neutral_items)
            boxes = {p.stem: r.box for p, r in zip(paths, neutral_reads, strict=True)}
            neutral_by = {p.stem: r for p, r in zip(paths, neutral_reads, strict=True)}
            items = [{"path": str(t), "box": boxes[f]} for f, _, t, _ in renders]
            _, readings = run_worker(python, items)
            for (face, name, _, _), reading in zip(renders, readings, strict=True):
                label = intended_label(name)
                if reading.probs is None:
                    reads[face, name] = "no face"
                    continue
                before = neutral_by[face].probs or {}
                p = reading.probs[label]
                reads[face, name] = f"{p:.2f} ({p - before.get(label, 0.0):+.2f}) {reading.top}"
        except RecogniserError as exc:
            print(f"recogniser: {exc}")
    header = ("face", "preset", "gap", "jaw", "det U/L", "det", "seen gap jaw", "source", "reads")
    lines = [header] + [(*r, *([""] * (8 - len(r))), reads.get((r[0], r[1]), "")) for r in table]
    widths = [max(len(str(line[k])) for line in lines) for k in range(len(header))]
    for line in lines:
        print("  ".join(str(v).ljust(w) for v, w in zip(line, widths, strict=True)))
    if reads:
        intended = sum(
            1 for (face, name), v in reads.items() if v.split()[-1] == intended_label(name)
        )
        print(f"recogniser: {intended} of {len(reads)} renders read as intended")
    sheet = contact_sheet(rows, [p.stem for p in paths], ["input", *presets])
    sheet_path = out / "mouth_sheet.png"
    sheet.save(sheet_path)
    print(f"contact sheet: {sheet_path}")
    return 0


def contact_sheet(
    rows: list[list[Image.Image]], faces: list[str], columns: list[str]
) -> Image.Image:
    """The crops in a grid, each labelled with its face and column."""
    width, height = rows[0][0].size
    label = 18
    sheet = Image.new("RGB", (width * len(columns), (height + label) * len(rows)), "white")
    draw = ImageDraw.Draw(sheet)
    for j, (face, row) in enumerate(zip(faces, rows, strict=True)):
        for i, crop in enumerate(row):
            x, y = i * width, j * (height + label)
            sheet.paste(crop, (x, y + label))
            draw.text((x + 4, y + 2), f"{face} {columns[i]}", fill="black")
    return sheet


if __name__ == "__main__":
    sys.exit(main())

"""Every action unit on every face: the manipulation check, the fold margin, gaze leakage
and a contact sheet.

    python bench/aus.py [--faces-dir DIR] [--faces hopper,...] [--units 1,2,12,...]
                        [--intensity E] [--out DIR] [--zoom 2] [--no-margins]

Faces: the two bundled faces (hopper, astronaut, with their landmark files), and every
``*.jpg`` in ``--faces-dir`` (landmarks detected with dlib). For each face and unit it
renders what ``elasticgl render FACE --au UNIT`` writes and prints:

- the ``elasticgl check`` verdict against the unit's ``[check]`` (landmarks re-detected on
  the input and on the render, the mean of dlib on the image and its mirror image, as
  ``check`` does), and the changes of the measures the unit names (IOD); ``-`` for a unit
  that declares none (gaze, 11: the 68 points do not see them). A unit with a
  ``[unit.own_check]`` (the lids, where dlib misreads them) is judged by it (as
  ``render --check`` and ``elasticgl check`` judge it: ``action_units.with_own_checks``)
  instead: the warp's own moved landmarks and the share of each eye opening still shown
  (``elasticgl.face.unit_measures``), with dlib's verdict and changes printed beside. For
  every other unit that does not open the mouth the same measures on the warp's own moved
  landmarks are printed after dlib's (``warp pass|fail``), to tell a unit too weak from a
  detector that misreads the face;
- the fold margin: the first intensity, in steps of 0.1 up to 2.0, at which the warp
  folds (``>2.0``: none);
- for the gaze units, the leak: the largest displacement outside the eye openings (the
  polygons 36-41, 42-47 of the input landmarks) as a fraction of the largest inside, and
  in pixels.

It writes DIR/aus_sheet.png (faces x units, labelled face crops), DIR/<face>_aus.png (one
face's units at --zoom times the size) and DIR/aus.json with every figure. Needs the
landmarks extra (dlib).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from elasticgl import Renderer, render
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.core.grid import pixel_centres
from elasticgl.core.reference import displacement
from elasticgl.face.action_units import UnitSpec, load_library, parse_intensity
from elasticgl.face.detail import Region, rasterize_mask
from elasticgl.face.frame import interocular_distance
from elasticgl.face.landmarks import bundled_faces, detect_landmarks, detect_landmarks_mirrored
from elasticgl.face.landmarks import load_landmarks
from elasticgl.face.measures import check_expression, measure
from elasticgl.face.unit_expressions import compose
from elasticgl.face.action_units import with_own_checks
from elasticgl.face.unit_measures import own_check
from elasticgl.face.contact_sheet import TILE, face_crop, labelled_grid
from elasticgl.io.images import read_image, write_image


def faces(folder: Path | None) -> dict[str, tuple[Path, np.ndarray]]:
    """name -> (image path, landmarks): the ``--faces-dir`` photos (detected), the bundled."""
    out: dict[str, tuple[Path, np.ndarray]] = {}
    if folder is not None:
        for path in sorted(folder.glob("*.jpg")):
            out[path.stem] = (path, detect_landmarks(read_image(path)))
    for name, (image, points) in bundled_faces().items():
        out[name] = (image, load_landmarks(points))
    return out


def request(preset, points: np.ndarray, path: Path, intensity: float = 1.0) -> ExpressionRequest:
    """What ``elasticgl render PATH --au UNIT`` asks for: the mouth opens (auto), creases at
    the command's default 1, the face's fade, no detail."""
    return ExpressionRequest(
        presets=((preset, 1.0),),
        faces=(points,),
        intensity=intensity,
        use_detail=False,
        image_path=path,
        creases=1.0,
    )


def fold_margin(preset, points: np.ndarray, path: Path, shape: tuple[int, int]) -> str:
    """The first intensity (steps of 0.1, 1.0-2.0) at which the warp or, for a unit that
    opens the mouth, either of its sheets folds; '1.0!' when 1 does (``--intensity`` on top
    of E: it scales every d0 and the jaw drop)."""
    for k in range(10, 21):
        s = k / 10
        expr = build_expression(request(preset, points, path, s), shape=shape)
        if not expr.controls and expr.mouth is None:
            return ">2.0"
        mouth = expr.mouth_folds
        if expr.fold_report.folds or (mouth is not None and mouth.folds):
            return f"{s:.1f}" + ("!" if k == 10 else "")
    return ">2.0"


def own_opening(expr, points: np.ndarray) -> dict[str, float]:
    """The warp's own change of the inner-lip gap and of the chin's drop (IOD): the inner
    lips 61-63 moved by the upper sheet, 65-67 and the chin 8 by the lower one (docs/mouth.md),
    measured as ``check`` measures."""
    from elasticgl.core.mouth import sheet

    moved = np.array(points, dtype=np.float64)
    for side, idx in (("upper", [61, 62, 63]), ("lower", [65, 66, 67, 8])):
        d, _ = sheet(moved[idx], expr.controls, expr.mouth, side, mobility=expr.mobility)
        moved[idx] = moved[idx] + d
    before, after = measure(points), measure(moved)
    return {k: after[k] - before[k] for k in ("mouth_opening", "jaw_drop")}


def gaze_leak(controls, points: np.ndarray, shape: tuple[int, int]) -> tuple[float, float]:
    """(largest |d| outside the eye openings / largest inside, largest outside in px)."""
    eyes = [Region(points[36:42], 0.0), Region(points[42:48], 0.0)]
    lo = np.floor(points[17:48].min(axis=0) - 0.5 * interocular_distance(points)).astype(int)
    hi = np.ceil(points[17:48].max(axis=0) + 0.5 * interocular_distance(points)).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], shape[1]), min(hi[1], shape[0])
    inside = rasterize_mask(shape, eyes)[y0:y1, x0:x1] > 0.5
    centres = pixel_centres((y1 - y0, x1 - x0)) + np.array([x0, y0])
    d = np.hypot(*displacement(centres.reshape(-1, 2), controls).T).reshape(inside.shape)
    out_max = float(d[~inside].max())
    return out_max / float(d[inside].max()), out_max


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faces-dir", type=Path, help="a folder of more face photos (*.jpg)")
    parser.add_argument("--faces", help="comma-separated face names (default: all)")
    parser.add_argument("--units", help="comma-separated unit numbers (default: all)")
    parser.add_argument("--intensity", default="E", help="FACS letter or number (default E)")
    parser.add_argument("--out", type=Path, default=Path("bench_aus"))
    parser.add_argument("--zoom", type=int, default=2, help="zoom of the per-face sheets")
    parser.add_argument("--no-margins", action="store_true", help="skip the fold margins")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    library = load_library()
    intensity = parse_intensity(args.intensity, where="--intensity")
    numbers = [int(n) for n in args.units.split(",")] if args.units else [u.number for u in library]
    for n in numbers:
        library.unit(n)
    all_faces = faces(args.faces_dir)
    names = args.faces.split(",") if args.faces else list(all_faces)
    results: dict[str, dict] = {}
    table: dict[int, list[str]] = {n: [] for n in numbers}
    rows: list[tuple[str, Image.Image]] = []
    failed = checked = 0
    print(f"{'face':<22} {'unit':<5} {'check':<5} {'fold':>5}  changes (IOD) / leak")
    with Renderer() as renderer:
        for face in names:
            image_path, points = all_faces[face]
            image = read_image(image_path)
            shape = image.shape[:2]
            boxes: list = []
            neutral_pts = detect_landmarks_mirrored(image, boxes=boxes)
            zoomed = [(f"{face}\n(the photo)", face_crop(image, points, _tile(args.zoom)))]
            for n in numbers:
                spec = UnitSpec(n, None, intensity)
                preset = compose([spec], library=library)
                expr = build_expression(request(preset, points, image_path), shape=image.shape)
                result = render(image, expr, renderer=renderer)
                entry: dict = {}
                verdict, changes = "-", ""
                if preset.check:
                    checked += 1
                    try:
                        report = with_own_checks(
                            check_expression(
                                neutral_pts,
                                detect_landmarks_mirrored(result, fallback=boxes[0]),
                                preset.check,
                                preset=preset.name,
                            ),
                            preset,
                            points,
                            expr.controls,
                            mobility=expr.mobility,
                            library=library,
                        )
                        verdict = "pass" if report.passed else "FAIL"
                        wanted = {r.measure for r in preset.check}
                        changes = " ".join(
                            f"{r.measure} {r.change:+.3f}"
                            + ("" if r.passed else f" (needs {r.requirement.wanted})")
                            for r in report.rows
                            if r.measure in wanted and r.requirement is not None
                        )
                        entry["check"] = report.to_dict()
                    except Exception as exc:  # no face found on the render: a failure too
                        verdict, changes, report = "FAIL", f"({exc})", None
                    if report is not None and report.own:  # the warp's own motion judges
                        dlib = "pass" if report.dlib_passed else "fail"
                        own_text = " ".join(o.text for o in report.own)
                        changes = f"warp: {own_text} | dlib {dlib}: {changes}"
                        entry["dlib_verdict"] = dlib.replace("fail", "FAIL")
                        entry["own_check"] = own_text
                    elif library.unit(n).mouth is None:  # the warp's own landmarks, beside
                        warp = own_check(
                            points, expr.controls, preset.check, mobility=expr.mobility
                        )
                        entry["warp_verdict"] = "pass" if warp.passed else "FAIL"
                        changes += f" | warp {entry['warp_verdict'].lower()}: " + " ".join(
                            f"{r.measure} {r.change:+.3f}" for r in warp.rows if r.requirement
                        )
                    if verdict == "FAIL":
                        failed += 1
                if expr.mouth is not None:
                    own = own_opening(expr, points)
                    changes += " | warp: " + " ".join(f"{k} {v:+.3f}" for k, v in own.items())
                    entry["own"] = own
                if library.unit(n).region == "gaze":
                    placed = preset.place(points, image_path=image_path, use_detail=False)
                    if placed.controls:
                        ratio, pixels = gaze_leak(placed.controls, points, shape)
                        iod = interocular_distance(points)
                        changes = (
                            f"leak outside the eyes: {ratio:.1%} of the iris motion, "
                            f"{pixels:.2f} px ({pixels / iod:.4f} IOD)"
                        )
                        entry["leak"] = {"ratio": ratio, "px": pixels, "iod": pixels / iod}
                margin = "-" if args.no_margins else fold_margin(preset, points, image_path, shape)
                entry["fold_margin"] = margin
                entry["verdict"] = verdict
                print(f"{face:<22} AU{n:<3} {verdict:<5} {margin:>5}  {changes}")
                table[n].append(verdict)
                results.setdefault(face, {})[str(n)] = entry
                tile = face_crop(result, points, _tile(args.zoom))
                zoomed.append((f"AU{spec.code}\n{library.unit(n).name}", tile))
                rows.append((f"{face} AU{n}", tile.resize(TILE, Image.Resampling.LANCZOS)))
            write_image(args.out / f"{face}_aus.png", labelled_grid(zoomed, columns=6))
            sys.stdout.flush()
    sheet = labelled_grid(
        [(label.replace(" ", "\n", 1), tile) for label, tile in rows], columns=len(numbers)
    )
    write_image(args.out / "aus_sheet.png", sheet)
    (args.out / "aus.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    print()
    print("| unit | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for n in numbers:
        cells = [v if v != "FAIL" else "**fail**" for v in table[n]]
        print(f"| AU{n} {library.unit(n).name} | " + " | ".join(cells) + " |")
    print()
    print("\n".join(unit_table(results, library, numbers)))
    print(f"check: {checked - failed} of {checked} pass; sheets in {args.out}")
    return 1 if failed else 0


def _margin_key(margin: str) -> float:
    return 9.0 if margin.startswith(">") else float(margin.rstrip("!"))


def unit_table(results: dict[str, dict], library, numbers: list[int]) -> list[str]:
    """The docs/aus.md table, one row per unit: its check, how many faces pass, the least
    fold margin over the faces and the faces it fails on (the gaze units: the leak)."""
    lines = [
        "| AU | `[unit.check]` | passes | least fold margin | fails on | warp's own landmarks |",
        "|---|---|---|---|---|---|",
    ]
    for n in numbers:
        unit = library.unit(n)
        cells = [(face, units[str(n)]) for face, units in results.items() if str(n) in units]
        check = ", ".join(dict.fromkeys(f"{r.key} {r.text}" for r in unit.check)) or "-"
        if unit.own_check:  # judged by the warp's own motion (dlib's reading beside)
            own = [f"{r.key} {r.text}" for r in unit.own_check.requirements]
            own += [f"opening_shown_{eye} <= {share:g}" for eye, share in unit.own_check.opening]
            check = f"own: {', '.join(dict.fromkeys(own))} (dlib: {check})"
        verdicts = [e["verdict"] for _, e in cells]
        passes = f"{verdicts.count('pass')} of {len(verdicts)}" if unit.check else "- (no measure)"
        margins = [e["fold_margin"] for _, e in cells if e["fold_margin"] != "-"]
        margin = min(margins, key=_margin_key) if margins else "-"
        fails = ", ".join(face for face, e in cells if e["verdict"] == "FAIL")
        leaks = [e["leak"] for _, e in cells if "leak" in e]
        if leaks:
            worst = max(leaks, key=lambda leak: leak["ratio"])
            fails = (
                f"outside the eye openings up to {worst['ratio']:.1%} of the iris motion "
                f"({max(leak['px'] for leak in leaks):.1f} px, "
                f"{max(leak['iod'] for leak in leaks):.3f} IOD)"
            )
        warp = [e["warp_verdict"] for _, e in cells if "warp_verdict" in e]
        own = f"{warp.count('pass')} of {len(warp)}" if warp else "-"
        if any("dlib_verdict" in e for _, e in cells):
            dlib = [e["dlib_verdict"] for _, e in cells if "dlib_verdict" in e]
            own = f"judged by them; dlib {dlib.count('pass')} of {len(dlib)}"
        lines.append(f"| {n} | {check} | {passes} | {margin} | {fails} | {own} |")
    return lines


def _tile(zoom: int) -> tuple[int, int]:
    return (TILE[0] * zoom, TILE[1] * zoom)


if __name__ == "__main__":
    sys.exit(main())

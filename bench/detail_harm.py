"""Does the detail pass do harm? The blotch figure and the fine-band energy, per face.

    python bench/detail_harm.py [--faces DIR] [--out DIR] [--cases happy,happy@1.5,...]

For every face (the photos in ``--faces DIR``, default the test photographs in tests/data,
and the two bundled faces) and every case, renders the preset with and without
its detail pass and prints :func:`elasticgl.face.detail.detail_change`:

  - blotch  99th percentile, inside the face box, of the low-frequency change the detail
            adds (luma of with - without, blurred with a Gaussian of sigma IOD/8), grey
            levels; the goal is <= 4
  - fine    RMS of the rest of that change (the fine bands) inside the detail regions,
            grey levels: what the pass adds, which must stay visible

Cases: ``happy`` (its own detail photo, the astronaut), ``happy@1.5`` (intensity 1.5),
``fear+astronaut`` and ``fear+hopper`` (``--preset fear --detail PHOTO``), every other
bundled preset whose TOML names a detail photo, and ``happy:ratio``, ``happy@1.5:ratio``
(``--detail-mode ratio``: the ratio image of the bundled smiling/neutral pair, docs/method.md
E8) and the same for every other preset with a ratio pair. A case whose detail photo is the face
itself is skipped (the pass skips it too). ``--out DIR`` also writes each pair of renders
and a 2x crop of the face (with detail | without) for looking at.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from elasticgl import Renderer, load_preset
from elasticgl.face.detail import detail_change, face_box, rasterize_mask
from elasticgl.face.landmarks import bundled_faces, landmarks_for_image
from elasticgl.face.presets import list_presets
from elasticgl.io.images import read_image, write_image


#: The default --faces folder: the small test copies (tests/data/README.md).
TEST_FACES = Path(__file__).resolve().parents[1] / "tests" / "data"


def faces(folder: Path) -> list[tuple[str, Path]]:
    """(name, image path): the photos in ``folder`` (if any), then the bundled faces."""
    out = [(p.stem, p) for p in sorted(folder.glob("*.jpg"))] if folder.is_dir() else []
    out += [(name, image) for name, (image, _) in bundled_faces().items()]
    return out


def cases() -> list[tuple[str, str, float, str | None, str]]:
    """(label, preset, intensity, detail photo or None for the preset's own, detail mode)."""
    astronaut, _ = bundled_faces()["astronaut"]
    hopper, _ = bundled_faces()["hopper"]
    out = [
        ("happy", "happy", 1.0, None, "bands"),
        ("happy@1.5", "happy", 1.5, None, "bands"),
        ("fear+astronaut", "fear", 1.0, str(astronaut), "bands"),
        ("fear+hopper", "fear", 1.0, str(hopper), "bands"),
    ]
    for preset in list_presets():
        if preset.detail is not None and preset.detail.photo is not None and preset.name != "happy":
            out.append((preset.name, preset.name, 1.0, None, "bands"))
    for preset in list_presets():
        if preset.detail is not None and preset.detail.ratio_photo is not None:
            out.append((f"{preset.name}:ratio", preset.name, 1.0, None, "ratio"))
            if preset.name == "happy":
                out.append(("happy@1.5:ratio", "happy", 1.5, None, "ratio"))
    return out


def crop_pair(a: np.ndarray, b: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """The face box of ``a`` and ``b`` side by side, at 2x (nearest)."""
    rows, cols = face_box(landmarks, a.shape[:2])
    pair = np.concatenate([a[rows, cols, :3], b[rows, cols, :3]], axis=1)
    return np.repeat(np.repeat(pair, 2, axis=0), 2, axis=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--faces", type=Path, default=TEST_FACES, help="a folder of photos")
    parser.add_argument("--out", type=Path, default=None, help="write renders and crops here")
    parser.add_argument("--cases", default=None, help="comma-separated case labels")
    args = parser.parse_args(argv)
    chosen = cases()
    if args.cases:
        wanted = args.cases.split(",")
        chosen = [c for c in chosen if c[0] in wanted]
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    header = f"{'face':24s}" + "".join(f"{label:>22s}" for label, *_ in chosen)
    print("blotch / fine (grey levels): blotch <= 4 is the goal; fine is what the pass adds")
    print(header)
    worst = 0.0
    with Renderer() as renderer:
        for name, path in faces(args.faces):
            image = read_image(path)
            points = landmarks_for_image(path, image)
            cells = []
            for label, preset_name, intensity, photo, mode in chosen:
                placed = load_preset(preset_name).place(
                    points,
                    intensity=intensity,
                    detail_photo=photo,
                    image_path=path,
                    detail_mode=mode,
                )
                if placed.detail is None:
                    cells.append(f"{'-':>22s}")
                    continue
                with_d = renderer.render(image, placed.controls, detail=placed.detail)
                without = renderer.warp(image, placed.controls)
                region = rasterize_mask(image.shape[:2], placed.detail.regions)
                change = detail_change(with_d, without, points, region=region)
                worst = max(worst, change.blotch)
                cells.append(f"{change.blotch:>12.1f} / {change.fine:5.2f}  ")
                if args.out is not None:
                    stem = f"{name}_{label}".replace(":", "-")
                    write_image(args.out / f"{stem}.png", with_d)
                    write_image(args.out / f"{stem}_nodetail.png", without)
                    write_image(args.out / f"{stem}_crop2x.png", crop_pair(with_d, without, points))
            print(f"{name:24s}" + "".join(cells), flush=True)
    print(f"worst blotch: {worst:.1f} grey levels")
    return 0


if __name__ == "__main__":
    sys.exit(main())

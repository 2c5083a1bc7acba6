"""Regenerate docs/images/mouth_before_after.png and mouth_close.png:
`python docs/make_mouth_images.py`.

The bundled faces only (Grace Hopper, public domain; the astronaut, public domain): for
happy and surprise, the closed variant (``--mouth closed``, what elasticgl rendered before
the mouth could open) beside the two-sided render with the automatic interior, the mouth
and chin enlarged 2x. mouth_close.png: the smiling astronaut with sad, anger and fear,
before (sad and anger: the one-sided warp, which squashes her teeth into a strip; fear:
the sheets with no closing, ``close = 0``) beside today's render, whose lower lip closes
over the teeth first.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from elasticgl import Renderer
from elasticgl.face import mouth as face_mouth
from elasticgl.face.frame import interocular_distance
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.face.presets import load_preset
from elasticgl.io.images import read_image, write_image
from elasticgl.resources import data_dir

OUT = Path(__file__).resolve().parent / "images" / "mouth_before_after.png"
CLOSE_OUT = OUT.parent / "mouth_close.png"
CLOSING = ("sad", "anger", "fear")
FACES = (("hopper", "hopper.jpg"), ("astronaut", "astronaut.png"))
PRESETS = ("happy", "surprise")
ZOOM = 2


def panel(image: np.ndarray, points: np.ndarray, text: str) -> np.ndarray:
    """The mouth and chin, 1.8 x 1.5 IOD, at IOD = 80 px, enlarged ZOOM times, labelled."""
    iod = interocular_distance(points)
    c = points[48:68].mean(axis=0)
    box = (c[0] - 0.9 * iod, c[1] - 0.6 * iod, c[0] + 0.9 * iod, c[1] + 0.9 * iod)
    crop = Image.fromarray(np.ascontiguousarray(image[..., :3])).crop(
        tuple(round(float(v)) for v in box)
    )
    big = crop.resize((144 * ZOOM, 120 * ZOOM), Image.LANCZOS)
    draw = ImageDraw.Draw(big)
    draw.rectangle([0, 0, 8 + 6 * len(text), 16], fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(big)


def main() -> None:
    rows = []
    with Renderer() as renderer:
        for face, file in FACES:
            image = read_image(data_dir() / file)
            pts = sample_landmarks(face)
            panels = [panel(image, pts, f"{face}: neutral")]
            for name in PRESETS:
                preset = load_preset(name)
                closed = preset.place(pts, use_detail=False)
                panels.append(
                    panel(renderer.render(image, closed.controls), pts, f"{name}: before (closed)")
                )
                opened = preset.place(pts, use_detail=False, mouth=True)
                both, layer = face_mouth.mouth_layer(
                    image, pts, opened.controls, opened.sides, opened.jaw, close=opened.close
                )
                source = layer.interior.source if layer and layer.interior else "closed"
                out = renderer.render(image, both, mouth=layer)
                panels.append(panel(out, pts, f"{name}: lips part ({source})"))
            rows.append(_row(panels))
        closing = _closing(renderer)
    gap = np.full((6, rows[0].shape[1], 3), 255, np.uint8)
    sheet = np.concatenate([rows[0], gap, rows[1]], axis=0)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_image(OUT, sheet)
    write_image(CLOSE_OUT, closing)
    print(OUT)
    print(CLOSE_OUT)


def _row(panels: list[np.ndarray]) -> np.ndarray:
    gap = np.full((panels[0].shape[0], 6, 3), 255, np.uint8)
    row = panels[0]
    for p in panels[1:]:
        row = np.concatenate([row, gap, p], axis=1)
    return row


def _closing(renderer: Renderer) -> np.ndarray:
    """The smiling astronaut: each closing preset before and now (module docstring)."""
    image = read_image(data_dir() / "astronaut.png")
    pts = sample_landmarks("astronaut")
    panels = [panel(image, pts, "astronaut: smiling")]
    for name in CLOSING:
        preset = load_preset(name)
        opened = preset.place(pts, use_detail=False, mouth=True)
        if preset.mouth is not None and not preset.mouth.close_only:
            both, layer = face_mouth.mouth_layer(
                image, pts, opened.controls, opened.sides, opened.jaw
            )
            before = renderer.render(image, both, mouth=layer)
        else:
            before = renderer.render(image, preset.place(pts, use_detail=False).controls)
        panels.append(panel(before, pts, f"{name}: before"))
        both, layer = face_mouth.mouth_layer(
            image, pts, opened.controls, opened.sides, opened.jaw, close=opened.close
        )
        panels.append(panel(renderer.render(image, both, mouth=layer), pts, f"{name}: closes"))
    return _row(panels)


if __name__ == "__main__":
    main()

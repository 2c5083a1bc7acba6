"""Regenerate the README's pictures that belong to the warp: `python docs/make_readme_images.py`.

docs/images/before_after.png: the bundled sample portrait, its example smile scene
(elasticgl/data/hopper_smile.toml) drawn as in the paper's Figure 1, and the warp.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from elasticgl import Renderer
from elasticgl.io.images import read_image, write_image
from elasticgl.io.overlay import draw_controls
from elasticgl.resources import data_dir
from elasticgl.io.scene import load_scene

OUT = Path(__file__).resolve().parent / "images"


def label(image: np.ndarray, text: str) -> np.ndarray:
    img = Image.fromarray(image)
    draw = ImageDraw.Draw(img)
    draw.rectangle([0, 0, 8 + 7 * len(text), 18], fill=(0, 0, 0))
    draw.text((4, 3), text, fill=(255, 255, 255))
    return np.asarray(img)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    image = read_image(data_dir() / "hopper.jpg")
    scene = load_scene(data_dir() / "hopper_smile.toml")
    with Renderer() as renderer:
        warped = renderer.warp(image, scene.controls)
    top, bottom, left, right = 130, 370, 140, 400  # the face
    crop = lambda a: np.ascontiguousarray(a[top:bottom, left:right, :3])  # noqa: E731
    shifted = [c.replace(x=c.x - left, y=c.y - top) for c in scene.controls]
    overlay = draw_controls(crop(image), shifted, scale=1)
    panels = [
        label(crop(image), "neutral"),
        label(overlay, "control vectors"),
        label(crop(warped), "elasticgl render"),
    ]
    gap = np.full((bottom - top, 6, 3), 255, np.uint8)
    row = np.concatenate([panels[0], gap, panels[1], gap, panels[2]], axis=1)
    write_image(OUT / "before_after.png", row)
    print(OUT / "before_after.png")


if __name__ == "__main__":
    main()

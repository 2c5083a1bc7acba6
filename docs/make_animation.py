"""Make ``docs/images/happy.webp``: the bundled sample going neutral -> happy -> neutral.

    python docs/make_animation.py [-o docs/images/happy.webp] [--fps 20]

The whole sample (512x600) is rendered with the bundled ``happy`` preset (its vectors and
its astronaut detail pass) along a ping-pong timeline: 0.9 s into the smile, 0.3 s held,
0.9 s back, 0.3 s held on the neutral face, looping. Each frame is then cropped to the face
and box-filtered to 216x252, and the frames are written as a lossy (quality 90) animated
WebP. It shows how the Python API composes: ``frames`` yields each frame, the caller
changes it, ``open_video`` streams it into the file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image

from elasticgl.animate import frames, write_frames
from elasticgl.io.images import read_image
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.resources import data_dir
from elasticgl.io.timeline import Timeline
from elasticgl.io.video import open_video

#: The face in the sample (x0, y0, x1, y1), and the size it is scaled to (0.75x).
CROP = (120, 96, 408, 432)
SIZE = (216, 252)
HERE = Path(__file__).resolve().parent


def crop(frame: np.ndarray) -> np.ndarray:
    """The face of a frame, box-filtered down to :data:`SIZE`."""
    return np.asarray(Image.fromarray(frame).resize(SIZE, Image.BOX, box=CROP))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, default=HERE / "images" / "happy.webp")
    parser.add_argument("--fps", type=float, default=20.0)
    args = parser.parse_args()

    image = read_image(data_dir() / "hopper.jpg")
    points = sample_landmarks("hopper")
    timeline = Timeline.from_presets(["happy"], duration=2.4, loop="ping-pong", hold=0.3)
    stream = frames(image, timeline, fps=args.fps, landmarks=points)
    try:
        with open_video(args.output, fps=args.fps, loop=True, lossless=False) as writer:
            cropped = (crop(f) for f in stream)
            n = write_frames(writer, cropped, total=timeline.frame_count(args.fps))
    finally:
        stream.close()  # releases the renderer it made
    size = args.output.stat().st_size
    print(f"wrote {args.output} ({n} frames, {SIZE[0]}x{SIZE[1]}, {size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()

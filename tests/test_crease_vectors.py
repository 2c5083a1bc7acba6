"""Per-vector crease strength (``creases = S`` on a ``[[vector]]``; face/crease_vectors.py):
parsed and written back, its share of the motion, the render, the manifest, an animation.
The tests take anger, a bundled preset none of whose vectors carries a strength of its own
(disgust's AU9 bridge lift carries 0.4)."""

from __future__ import annotations

import csv
import dataclasses
import itertools
import re
import tomllib

import numpy as np
import pytest

from elasticgl.apps.cli.command import main
from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.crease_vectors import vector_crease_weights
from elasticgl.face.landmarks import bundled_faces, load_landmarks
from elasticgl.face.preset_format import parse_preset
from elasticgl.face.presets import dumps_preset, load_preset
from elasticgl.io.images import read_image


@pytest.fixture(scope="module")
def hopper():
    image_path, landmarks_path = bundled_faces()["hopper"]
    return image_path, landmarks_path, read_image(image_path), load_landmarks(landmarks_path)


def _with_vector_creases(tmp_path, name: str, value: str, *, which: int | None = None):
    """A copy of bundled preset ``name`` with ``creases = value`` on its vectors (all, or
    only the ``which``-th ``[[vector]]``)."""
    text = load_preset(name).path.read_text(encoding="utf-8")
    count = 0

    def add(match: re.Match[str]) -> str:
        nonlocal count
        count += 1
        keep = which is not None and count != which + 1
        return match.group(0) if keep else f"{match.group(0)}creases = {value}\n"

    text = re.sub(r"^\[\[vector\]\]\n", add, text, flags=re.MULTILINE)
    assert count > 0
    out = tmp_path / f"{name}_{value}_{which}.toml"
    out.write_text(text, encoding="utf-8")
    return out


def test_a_vector_takes_creases_and_writes_it_back(tmp_path):
    path = _with_vector_creases(tmp_path, "anger", "0.5", which=0)
    preset = load_preset(path)
    own = [v.creases for v in preset.vectors[preset.unit_vectors :]]
    assert own[0] == 0.5 and all(c == 1.0 for c in own[1:])
    again = parse_preset(tomllib.loads(dumps_preset(preset)), path=path)
    assert again.vectors == preset.vectors
    bad = path.read_text().replace("creases = 0.5", "creases = -1", 1)
    path.write_text(bad)
    with pytest.raises(UserError, match=r"vector #1: 'creases' must be"):
        load_preset(path)


def test_the_weights_are_each_vectors_share_of_the_motion():
    left = ControlVector(x=30.0, y=40.0, sigma=12.0, d0=4.0, angle=90.0)
    right = ControlVector(x=90.0, y=40.0, sigma=12.0, d0=4.0, angle=90.0)
    c = vector_crease_weights((80, 120), [(left, 0.0), (right, 1.0)])
    assert c.shape == (80, 120) and c.dtype == np.float32
    assert c[40, 30] < 1e-3 and abs(c[40, 90] - 1.0) < 1e-3
    assert abs(c[40, 59] + c[40, 60] - 1.0) < 1e-4  # halfway (x = 60), equal shares
    scaled = [(left.replace(d0=1.2), 0.0), (right.replace(d0=1.2), 1.0)]
    near = (slice(25, 55), slice(15, 105))  # where both move more than STILL at either d0
    np.testing.assert_allclose(vector_crease_weights((80, 120), scaled)[near], c[near], atol=1e-5)
    assert np.all(vector_crease_weights((80, 120), [(left, 1.0), (right, 1.0)]) == 1.0)
    where = np.zeros((80, 120), bool)
    where[:, :60] = True
    only = vector_crease_weights((80, 120), [(left, 0.0), (right, 1.0)], where=where)
    assert np.all(only[:, 60:] == 1.0) and only[40, 30] < 1e-3


def _every_vector(name: str, value: float):
    """Bundled preset ``name`` with ``creases = value`` on every vector (its units' too)."""
    preset = load_preset(name)
    return dataclasses.replace(
        preset, vectors=tuple(dataclasses.replace(v, creases=value) for v in preset.vectors)
    )


@pytest.mark.gl
def test_vector_strengths_scale_the_layer_as_the_global_strength_does(hopper, renderer):
    """The layer is linear in the map's weights and in the strength: every vector at 2 is
    the global --creases 2, every vector at 0 is no layer (to the 8-bit rounding)."""
    _, _, image, points = hopper

    def render(preset, creases: float) -> np.ndarray:
        built = build_expression(
            ExpressionRequest(presets=((preset, 1.0),), faces=(points,), creases=creases),
            shape=image.shape,
        )
        return renderer.render(
            image,
            built.controls,
            detail=built.detail,
            mouth=built.mouth,
            mobility=built.mobility,
            creases=built.creases,
        ).astype(np.float64)

    without = render("anger", 0.0)
    double = render("anger", 2.0)
    assert np.abs(double - without).max() > 10  # the layer is there
    assert np.abs(render(_every_vector("anger", 2.0), 1.0) - double).max() <= 1.0
    assert np.abs(render(_every_vector("anger", 0.0), 1.0) - without).max() <= 1.0
    half = render(_every_vector("anger", 0.5), 1.0)
    assert np.abs(half - render("anger", 0.5)).max() <= 1.0


def test_the_provenance_and_the_manifest_record_vector_strengths(tmp_path, hopper):
    image_path, landmarks_path, image, points = hopper
    path = _with_vector_creases(tmp_path, "anger", "0.5", which=0)
    built = build_expression(
        ExpressionRequest(presets=((path, 1.0),), faces=(points,), creases=1.0),
        shape=image.shape,
    )
    recorded = built.provenance.to_dict()["vector_creases"].split(",")
    assert "0.5" in recorded and len(recorded) == len(built.creases.vectors)
    plain = build_expression(
        ExpressionRequest(presets=(("anger", 1.0),), faces=(points,), creases=1.0),
        shape=image.shape,
    )
    assert "vector_creases" not in plain.provenance.to_dict() and not plain.creases.vectors
    out = tmp_path / "out"
    args = ["batch", str(image_path), "--preset", str(path), "--landmarks", str(landmarks_path)]
    assert main([*args, "--manifest", "-q", "-o", str(out)]) == 0
    with (out / "manifest.csv").open(newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    assert '"vector_creases"' in row["provenance"] and "0.5" in row["provenance"]


@pytest.mark.gl
def test_an_animation_with_vector_strengths_deepens_smoothly(hopper, renderer):
    """Along neutral -> the preset (linear), the crease layer grows at every frame by steady
    steps, with a vector at half strength (one map for the clip: no shimmer)."""
    from elasticgl.animate import frames
    from elasticgl.io.timeline import Timeline

    _, _, image, points = hopper
    surprise = load_preset("surprise")
    units = surprise.unit_vectors  # the brow raisers (AU1, AU2) at half strength
    preset = dataclasses.replace(
        surprise,
        vectors=tuple(
            dataclasses.replace(v, creases=0.5) if k < units else v
            for k, v in enumerate(surprise.vectors)
        ),
    )
    timeline = Timeline.from_presets(["half"], duration=1.0, ease="linear")

    def clip(creases: float) -> list[np.ndarray]:
        stream = frames(
            image,
            timeline,
            fps=10,
            landmarks=points,
            renderer=renderer,
            creases=creases,
            presets={"half": preset},
        )
        return [f.astype(np.float64) for f in stream]

    layers = [a - b for a, b in zip(clip(1.0), clip(0.0), strict=True)]
    assert not layers[0].any()
    size = np.array([np.sqrt(np.mean(layer**2)) for layer in layers])
    assert np.all(np.diff(size) > 0), size
    steps = np.array([np.sqrt(np.mean((b - a) ** 2)) for a, b in itertools.pairwise(layers)])
    assert steps.max() < 2.0 * np.median(steps), steps
    # and the half-strength vector's share is shallower than with every vector at 1
    full = [
        a - b
        for a, b in zip(
            list(
                frames(
                    image,
                    timeline,
                    fps=10,
                    landmarks=points,
                    renderer=renderer,
                    creases=1.0,
                    presets={"half": load_preset("surprise")},
                )
            ),
            clip(0.0),
            strict=True,
        )
    ]
    assert np.abs(layers[-1]).sum() < np.abs(full[-1].astype(np.float64)).sum()


def test_the_preview_takes_a_presets_vector_strengths(tmp_path, hopper):
    from elasticgl.apps.preview.model import PreviewModel

    image_path, _, image, points = hopper
    path = _with_vector_creases(tmp_path, "anger", "0.5", which=0)
    model = PreviewModel(image, image_path=image_path, preset=str(path), landmarks=points)
    spec = model.frame_request().creases
    assert spec is not None and 0.5 in {c for _, c in spec.vectors}
    assert model.frame_request().creases is spec  # kept while nothing changes
    plain = PreviewModel(image, image_path=image_path, preset="anger", landmarks=points)
    assert plain.frame_request().creases.vectors == ()

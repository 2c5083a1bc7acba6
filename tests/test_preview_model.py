"""The preview's editing model without a window or GL: documents, Ctrl+S and its baking rules,
file watching, playback, fold checks, undo messages and what each frame renders.

tests/test_window.py checks the same behaviour through the real window, where the picture
matters (what the window shows equals what ``elasticgl render`` gives for the saved file).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from elasticgl.apps.preview.files import save_target
from elasticgl.apps.preview.model import FrameRequest, PreviewModel
from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.face.presets import load_preset
from elasticgl.io.images import read_image, write_image
from elasticgl.io.scene import load_scene, save_scene
from elasticgl.resources import data_dir, preset_dir

W, H = 160, 120

CONTROLS = (
    ControlVector(60.0, 50.0, 12.0, 6.0, angle=30.0),
    ControlVector(110.0, 70.0, 10.0, 5.0, angle=200.0, sigma_q=7.0),
)


@pytest.fixture
def files(tmp_path: Path, smooth_image) -> tuple[Path, Path]:
    image_path = tmp_path / "face.png"
    write_image(image_path, smooth_image(np.random.default_rng(3), (H, W)))
    scene_path = tmp_path / "face.toml"
    save_scene(scene_path, CONTROLS, image="face.png")
    return image_path, scene_path


@pytest.fixture
def no_detector(monkeypatch) -> None:
    """The landmark detector finds no face (what it says on the test image; loading it takes
    seconds, and tests/test_window.py runs the real one)."""
    import elasticgl.face.landmarks

    def no_face(image_path, image, **kwargs):
        if image_path is not None and Path(image_path).parent == data_dir():
            return sample_landmarks(Path(image_path).stem)
        raise UserError("no face found in the image")

    monkeypatch.setattr(elasticgl.face.landmarks, "landmarks_for_image", no_face)


def scene_model(image_path: Path, **options) -> PreviewModel:
    options.setdefault("scene", image_path.with_suffix(".toml"))
    return PreviewModel(
        read_image(image_path), image_path=image_path, output_dir=image_path.parent, **options
    )


def hopper_model(tmp_path: Path, **options) -> PreviewModel:
    image_path = data_dir() / "hopper.jpg"
    return PreviewModel(
        read_image(image_path), image_path=image_path, output_dir=tmp_path, **options
    )


def _bump(path: Path) -> None:
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 2_000_000_000))


def _write_later(path: Path, text: str) -> None:
    """Write ``text`` with an mtime surely newer than the last one (coarse file systems)."""
    path.write_text(text)
    _bump(path)


def drag(model: PreviewModel, c: ControlVector, by: tuple[float, float]) -> None:
    """Drag the red point of ``c`` by ``by`` image pixels, as the window's events do."""
    assert model.editor.press(c.x, c.y, tolerance=3.0) is not None
    model.editor.move(c.x + by[0], c.y + by[1])
    model.editor.release()


# --------------------------------------------------------------------------- documents


def test_a_scene_opens_with_its_vectors_and_saves_to_itself(files):
    image_path, scene_path = files
    model = scene_model(image_path)
    assert model.editor.controls == CONTROLS
    assert model.document.kind == "scene" and model.document.path == scene_path
    assert model.document.save_path == scene_path
    assert model.document.label == "scene face.toml"
    assert model.detail is None and not model.editor.can_undo


def test_a_preset_and_a_scene_together_are_a_user_error(files):
    image_path, scene_path = files
    with pytest.raises(UserError, match="not both"):
        PreviewModel(read_image(image_path), preset="happy", scene=scene_path)


def test_a_preset_on_a_face_without_landmarks_says_it_needs_them(files, no_detector):
    image_path, _ = files
    with pytest.raises(UserError, match="presets need the face's landmarks"):
        PreviewModel(read_image(image_path), image_path=image_path, preset="happy")
    model = PreviewModel(read_image(image_path), image_path=image_path, output_dir="out")
    assert model.document.kind == "image" and model.editor.controls == ()
    assert model.document.save_path == Path("out") / "face.toml"


def test_bundled_files_are_saved_as_copies_in_the_output_folder(tmp_path):
    assert save_target(preset_dir() / "happy.toml", tmp_path) == tmp_path / "happy.toml"
    bundled_scene = data_dir() / "hopper_smile.toml"
    assert save_target(bundled_scene, tmp_path) == tmp_path / "hopper_smile.toml"
    mine = tmp_path / "sub" / "mine.toml"
    assert save_target(mine, tmp_path / "elsewhere") == mine
    model = hopper_model(tmp_path, preset="happy")
    assert model.document.kind == "preset" and model.document.preset.name == "happy"
    assert model.document.save_path == tmp_path / "happy.toml"
    assert model.detail is not None and len(model.editor.controls) > 4


def test_the_panels_preset_picker_switches_and_reports_a_bad_name(tmp_path):
    model = hopper_model(tmp_path, preset="happy")
    assert model.load_preset("sad")
    assert model.document.preset.name == "sad" and model.messages[-1][1].startswith("loaded")
    controls = model.editor.controls
    assert not model.load_preset("no-such-preset")
    assert model.messages[-1][0] == "error" and model.editor.controls == controls
    assert model.undo() and model.document.preset.name == "sad"  # the switch is one step


# --------------------------------------------------------------------------- Ctrl+S


def test_saving_a_scene_bakes_the_intensity_into_d0(files, tmp_path):
    image_path, scene_path = files
    model = scene_model(image_path)
    drag(model, CONTROLS[0], (-6.0, 3.0))
    model.set_intensity(0.8)
    edited = tuple(x.scaled(0.8) for x in model.editor.controls)
    assert model.save() == scene_path
    assert load_scene(scene_path).controls == edited  # numbers round-trip exactly
    assert load_scene(scene_path).image == image_path
    assert 'image = "face.png"' in scene_path.read_text()
    assert model.intensity == 1.0 and model.editor.controls == edited  # baked
    assert model.effective_controls() == edited  # the window shows the same as before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["face.png", "face.toml"]
    assert "with the intensity baked into d0" in model.messages[-1][1]
    assert not model.poll_files()  # our own write is not taken for an outside edit
    assert not [m for m in model.messages if "reloaded" in m[1]]


def test_saving_a_new_scene_writes_it_beside_the_image(files, tmp_path):
    image_path, _ = files
    model = PreviewModel(read_image(image_path), image_path=image_path, output_dir=tmp_path / "o")
    (tmp_path / "o").mkdir()
    model.editor.add(30.0, 40.0)
    saved = model.save()
    assert saved == tmp_path / "o" / "face.toml"
    scene = load_scene(saved)
    assert scene.image.resolve() == image_path.resolve() and len(scene.controls) == 1
    assert 'image = "../face.png"' in saved.read_text()  # relative to the scene's folder
    assert model.document.kind == "scene" and model.document.path == saved


def test_ctrl_s_of_the_bundled_detail_scene_keeps_its_detail_source(tmp_path):
    bundled = data_dir() / "hopper_smile_detail.toml"
    original = bundled.read_bytes()
    model = hopper_model(tmp_path, scene=bundled)
    assert model.detail is not None and model.document.kind == "scene"
    model.save()
    saved = tmp_path / "hopper_smile_detail.toml"
    assert model.document.path == saved and bundled.read_bytes() == original
    assert (saved.parent / load_scene(saved).detail_table["source"]).resolve() == (
        data_dir() / "astronaut.png"
    ).resolve()
    assert model.detail is not None  # the saved copy's detail loads too


@pytest.mark.parametrize(
    ("slider", "intensity", "detail_on"), [(0.3, 0.5, True), (1.0, 0.5, True), (0.3, 1.0, False)]
)
def test_a_saved_detail_scene_says_what_the_window_shows(tmp_path, slider, intensity, detail_on):
    model = hopper_model(tmp_path, scene=data_dir() / "hopper_smile_detail.toml")
    full = model.detail.strength
    model.detail_strength = slider
    model.set_intensity(intensity)
    model.detail_enabled = detail_on
    shown = model.frame_request()
    model.save()
    table = load_scene(tmp_path / "hopper_smile_detail.toml").detail_table
    if detail_on:
        assert table["strength"] == full * slider * intensity
    else:
        assert table is None
    # the model now shows the saved file as it is: intensity and slider at 1
    assert model.intensity == 1.0 and model.detail_strength == 1.0
    assert (model.detail is not None) == detail_on
    after = model.frame_request()
    assert after.controls == shown.controls
    assert after.strength == pytest.approx(shown.strength, rel=1e-12)


def test_a_preset_saves_landmark_relative_and_never_over_the_bundled_file(tmp_path):
    bundled = (preset_dir() / "happy.toml").read_bytes()
    model = hopper_model(tmp_path, preset="happy")
    old_detail = model.detail
    c = model.editor.controls[0]
    drag(model, c, (3.0, -4.0))
    assert model.editor.controls[0] != c
    model.save()
    saved = tmp_path / "happy.toml"
    assert saved.is_file() and model.document.path == saved
    assert model.document.save_path == saved  # the copy is saved to from now on
    assert (preset_dir() / "happy.toml").read_bytes() == bundled
    # what 'render --preset saved' gives (its mouth opens: the vectors moving both sides)
    built = build_expression(
        ExpressionRequest(
            presets=((load_preset(saved), 1.0),), faces=(sample_landmarks("hopper"),)
        ),
        shape=model.image.shape,
    )
    for got, want in zip(built.controls, model.editor.controls, strict=True):
        assert (got.x, got.y, got.sigma, got.d0) == pytest.approx(
            (want.x, want.y, want.sigma, want.d0), abs=1e-6
        )
        assert got.theta % 360 == pytest.approx(want.theta % 360, abs=1e-6)
    # the detail regions are placed again for the saved vectors
    assert model.detail is not None and model.detail is not old_detail


def test_ctrl_s_of_a_preset_keeps_its_mirror_pairs_goals_and_anchors(tmp_path):
    original = load_preset("sad")
    assert any(v.mirror for v in original.vectors) and any(v.goal for v in original.vectors)
    saved = tmp_path / "sad.toml"
    model = hopper_model(tmp_path, preset="sad")
    model.save()  # unedited: the same preset
    assert load_preset(saved).vectors == original.vectors
    # edit one plain vector (the panel's x slider): only that vector changes
    sources = original.place(sample_landmarks("hopper"), use_detail=False).sources
    j = next(j for j, (k, _) in enumerate(sources) if not original.vectors[k].mirror)
    model.editor.update(j, x=model.editor.controls[j].x + 5.0)
    model.save()
    after = load_preset(saved).vectors
    changed = [k for k, (a, b) in enumerate(zip(after, original.vectors, strict=True)) if a != b]
    assert changed == [sources[j][0]]
    model.save()  # saving again changes nothing more
    assert load_preset(saved).vectors == after
    # on the other face the unedited vectors give the original's controls exactly
    astronaut = sample_landmarks("astronaut")
    got = load_preset(saved).place(astronaut, use_detail=False).controls
    want = original.place(astronaut, use_detail=False).controls
    assert [a == b for a, b in zip(got, want, strict=True)] == [k != j for k in range(len(want))]


# --------------------------------------------------------------------------- files on disk


def test_edits_on_disk_reload_the_scene_and_bad_ones_are_shown(files):
    image_path, scene_path = files
    model = scene_model(image_path)
    assert not model.poll_files()  # nothing changed
    _write_later(scene_path, "[[control]]\nx = 'left'\n")
    assert not model.poll_files()  # the document is not a shader: no recompile
    level, text = model.messages[-1]
    assert level == "error" and "face.toml" in text and "control #1" in text
    assert model.editor.controls == CONTROLS
    moved = (CONTROLS[0].replace(x=30.0), CONTROLS[1])
    save_scene(scene_path, moved)
    _bump(scene_path)
    model.poll_files()
    assert model.editor.controls == moved
    assert model.messages[-1] == ("info", "reloaded scene face.toml")
    assert model.undo() and model.editor.controls == CONTROLS  # a reload is one undo step
    scene_path.unlink()
    model.poll_files()  # a file being replaced may be missing for a moment: no error
    assert model.editor.controls == CONTROLS and model.messages[-1][0] == "info"


def test_a_changed_shader_file_asks_for_a_recompile(files, tmp_path):
    image_path, _ = files
    shaders = tmp_path / "shaders"
    shaders.mkdir()
    (shaders / "warp.frag").write_text("#version 330 core\n")
    (shaders / "notes.txt").write_text("not a shader\n")
    model = scene_model(image_path)
    model.shader_folder = shaders
    model.reset_watch()
    assert shaders / "warp.frag" in model.watched_files()
    assert shaders / "notes.txt" not in model.watched_files()
    _write_later(shaders / "notes.txt", "still not a shader\n")
    assert not model.poll_files()
    _write_later(shaders / "warp.frag", "#version 330 core\n// edited\n")
    assert model.poll_files()
    assert not model.poll_files()  # reported once
    model.shaders_compiled("warp.frag:4: error\n  here")
    assert model.shader_error == "warp.frag:4: error here"
    model.shaders_compiled(None)
    assert model.shader_error is None and model.messages[-1][1] == "shaders compile again"


def test_numbered_outputs_take_the_first_free_number(files, tmp_path):
    image_path, _ = files
    model = scene_model(image_path)
    assert model.numbered(".png") == tmp_path / "face-preview-001.png"
    (tmp_path / "face-preview-001.png").write_bytes(b"")
    assert model.numbered(".png") == tmp_path / "face-preview-002.png"
    assert model.numbered(".mp4") == tmp_path / "face-preview-001.mp4"


# --------------------------------------------------------------------------- playback


def _smoothstep(u: float) -> float:
    return u * u * (3 - 2 * u)


def test_playback_weight_goes_neutral_expression_neutral(files):
    image_path, _ = files
    model = scene_model(image_path)
    model.set_intensity(0.5)
    assert model.weight() == 0.5 and model.effective_controls() == tuple(
        c.scaled(0.5) for c in CONTROLS
    )
    model.advance(1.0)
    assert model.play_time == 0.0  # not playing: time stands still
    model.play()
    assert model.weight() == 0.0  # the animation starts at neutral
    assert all(c.d0 == 0.0 for c in model.effective_controls())
    # 4 s per period at speed 1: 1.6 s up (smoothstep), 0.4 s hold, 1.6 s down, 0.4 s hold
    model.advance(1.0)
    assert model.weight() == pytest.approx(0.5 * _smoothstep(1.0 / 1.6))
    model.advance(0.9)
    assert model.weight() == pytest.approx(0.5)
    model.advance(1.9)
    assert model.weight() == pytest.approx(0.0)
    model.play(False)
    model.advance(5.0)
    assert model.play_time == pytest.approx(3.8)  # paused keeps its place
    assert model.weight() == pytest.approx(0.0)
    model.play_speed = 2.0  # twice as fast: the same weights at half the times
    model.play_time = 0.5
    assert model.weight() == pytest.approx(0.5 * _smoothstep(1.0 / 1.6))
    model.stop()
    assert not model.playing and model.weight() == 0.5


def test_frame_request_drops_the_detail_while_something_moves(tmp_path):
    model = hopper_model(tmp_path, scene=data_dir() / "hopper_smile_detail.toml")
    spec = model.detail
    model.detail_strength = 0.5
    still = model.frame_request()
    assert still.detail is spec and still.strength == spec.strength * 0.5
    assert still.controls == model.editor.controls
    model.play()
    model.advance(1.0)
    assert model.moving and model.frame_request().detail is None  # draft while moving
    model.draft_while_moving = False
    playing = model.frame_request()
    assert playing.detail is spec
    assert playing.strength == pytest.approx(spec.strength * 0.5 * _smoothstep(1.0 / 1.6))
    model.play(False)
    model.busy = True  # a panel slider is held
    model.draft_while_moving = True
    assert model.frame_request().detail is None
    model.busy = False
    model.detail_enabled = False
    assert model.frame_request().detail is None
    assert model.frame_request().same_as(model.frame_request())
    assert not still.same_as(FrameRequest(still.controls, None, 0.0))
    model.detail_enabled = True
    model.detail_failed(ValueError("the source is too small"))
    assert model.detail is None and model.messages[-1] == (
        "error",
        "detail off: the source is too small",
    )


# --------------------------------------------------------------------------- folds, undo


def test_a_folding_edit_is_reported_once_the_vectors_rest(files):
    image_path, _ = files
    model = scene_model(image_path)
    now = 0.0
    for _ in range(3):
        now += 0.5
        model.check_folds(now, model.effective_controls())
    assert model.fold_warning is None
    model.editor.update(0, d0=3 * CONTROLS[0].sigma)  # d0 > 1.65 sigma folds (E2)
    model.check_folds(now, model.effective_controls())
    assert model.fold_warning is None  # not while the edit may go on
    now += 0.5
    model.check_folds(now, model.effective_controls())
    assert model.fold_warning is not None and "#0" in model.fold_warning
    model.editor.undo()
    for _ in range(2):
        now += 0.5
        model.check_folds(now, model.effective_controls())
    assert model.fold_warning is None


def test_the_preview_shows_a_kept_fold_report_at_once(files, monkeypatch):
    """The results are the one fold cache's: controls checked before (by a render, the
    expression builder, an earlier edit) are reported without the pause or a new check."""
    from elasticgl.apps.preview.model import PREVIEW_FOLD_STEP
    from elasticgl.core import folds

    image_path, _ = files
    model = scene_model(image_path)
    folding = (CONTROLS[0].replace(d0=3 * CONTROLS[0].sigma), CONTROLS[1])
    kept = folds.FOLDS.check(folding, model.image.shape, step=PREVIEW_FOLD_STEP)
    monkeypatch.setattr(folds, "find_folds_scaled", None)  # any new check would raise
    model.check_folds(0.0, folding)  # no pause
    assert model.fold_warning == kept.describe(folding)
    model.check_folds(0.1, folding)
    assert model.fold_warning == kept.describe(folding)


def test_a_shown_fold_report_is_not_looked_up_again_while_nothing_changes(files, monkeypatch):
    """Idle frames do not look the report up again (the lookup hashes the mobility field);
    new vectors or a new mobility field do."""
    from elasticgl.apps.preview import model as preview_model

    image_path, _ = files
    model = scene_model(image_path)
    folding = (CONTROLS[0].replace(d0=3 * CONTROLS[0].sigma), CONTROLS[1])
    model.check_folds(0.0, folding)
    model.check_folds(1.0, folding)
    warning = model.fold_warning
    assert warning is not None
    lookups = []
    real = preview_model.FOLDS.get
    monkeypatch.setattr(
        preview_model.FOLDS, "get", lambda *a, **k: lookups.append(1) or real(*a, **k)
    )
    for now in (2.0, 3.0, 4.0):
        model.check_folds(now, folding)
    assert not lookups and model.fold_warning == warning
    model.check_folds(5.0, CONTROLS[:2])  # other vectors: looked up (and checked later)
    assert lookups
    lookups.clear()
    model.check_folds(6.0, CONTROLS[:2])
    model.check_folds(6.1, CONTROLS[:2])
    assert model.fold_warning is None
    model.mobility = np.ones(model.image.shape[:2], np.float32)  # a new field: looked up
    lookups.clear()
    model.check_folds(7.0, CONTROLS[:2])
    assert lookups


def test_no_fold_check_during_a_drag_or_playback(files):
    image_path, _ = files
    model = scene_model(image_path)
    folding = (CONTROLS[0].replace(d0=3 * CONTROLS[0].sigma), CONTROLS[1])
    model.play()
    model.check_folds(0.0, folding)
    model.check_folds(10.0, folding)
    assert model.fold_warning is None
    model.play(False)
    model.check_folds(10.0, folding)
    model.check_folds(10.5, folding)
    assert model.fold_warning is not None


def test_undo_redo_and_escape_say_what_they_did(files):
    image_path, _ = files
    model = scene_model(image_path)
    assert not model.undo() and model.messages[-1] == ("info", "nothing to undo")
    assert not model.redo() and model.messages[-1] == ("info", "nothing to redo")
    drag(model, CONTROLS[1], (5.0, 5.0))
    assert model.editor.selected == 1
    assert model.undo() and model.editor.controls == CONTROLS
    assert model.redo() and model.editor.controls[1] != CONTROLS[1]
    model.show_help = True
    model.escape()
    assert not model.show_help and model.editor.selected == 1
    model.escape()
    assert model.editor.selected is None


def test_intensity_must_be_finite_and_not_negative(files):
    image_path, _ = files
    model = scene_model(image_path)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="intensity"):
            model.set_intensity(bad)
    assert model.intensity == 1.0


def test_face_bounds_are_the_landmarks_or_else_the_vectors(files, tmp_path, no_detector):
    model = hopper_model(tmp_path, preset="happy")
    points = sample_landmarks("hopper")
    assert model.face_bounds() == pytest.approx((*points.min(axis=0), *points.max(axis=0)))
    image_path, _ = files  # no landmarks for this image: the vectors' 1-sigma circles
    model = scene_model(image_path)
    assert model.face_bounds() == pytest.approx((48.0, 38.0, 120.0, 80.0))
    model.editor.replace_all(())
    assert model.face_bounds() is None
    assert model.messages[-1] == ("info", "no face to frame: no landmarks and no vectors")


class _FakeVideo:
    def __init__(self, path, fps):
        self.path, self.fps, self.frames_written, self.closed = Path(path), fps, 0, None

    def write(self, frame):
        self.frames_written += 1

    def close(self):
        self.closed = "closed"

    def abort(self):
        self.closed = "aborted"


def test_recording_keeps_pace_with_the_clock_and_stops_on_a_resize(files, monkeypatch):
    import elasticgl.io.video
    from elasticgl.apps.preview.model import RECORD_CATCH_UP, RECORD_FPS

    made = []
    monkeypatch.setattr(
        elasticgl.io.video, "open_video", lambda p, fps: made.append(_FakeVideo(p, fps)) or made[-1]
    )
    image_path, _ = files
    model = scene_model(image_path)
    frame = np.zeros((8, 10, 3), np.uint8)
    assert model.frames_due(0.0, (10, 8)) == 0  # not recording
    target = model.start_recording(10.0, (10, 8))
    assert target == image_path.parent / "face-preview-001.mp4" and model.recording
    assert made[0].fps == RECORD_FPS
    assert model.frames_due(10.0, (10, 8)) == 1  # the first frame at once
    model.record(frame, 1)
    assert model.frames_due(10.01, (10, 8)) == 0  # ahead of the clock
    assert model.frames_due(10.0 + 3.5 / RECORD_FPS, (10, 8)) == 3  # off a frame edge
    assert model.frames_due(20.0, (10, 8)) == RECORD_CATCH_UP  # a long stall: a few copies
    model.record(frame, 2)
    assert model.frames_due(20.0, (12, 8)) == 0  # resized: a video has one size
    assert not model.recording and made[0].closed == "closed"
    assert model.messages[-1][1].endswith("(stopped: the window was resized)")
    assert "recorded 3 frames" in model.messages[-1][1]
    model.start_recording(0.0, (10, 8))
    assert model.stop_recording() is None and made[1].closed == "aborted"  # nothing recorded


# --------------------------------------------------------------------------- action units


def _rows(controls):
    return sorted(
        (round(c.x, 6), round(c.y, 6), round(c.d0, 6), round(c.theta, 6)) for c in controls
    )


def test_a_slider_per_action_unit_rebuilds_the_expression(tmp_path):
    """The sliders start from the preset's units (happy: 6 and 12 at 1, the rest 0); moving
    one composes the units on the preset again (12 at 0: happy's vectors of 6 alone), one
    undo step; --au units open on top of the preset."""
    from elasticgl.face.action_units import load_library
    from elasticgl.face.presets import load_preset
    from elasticgl.face.unit_expressions import with_units

    model = hopper_model(tmp_path, preset="happy", mouth="closed")  # the units alone
    sliders = {key: value for key, _, value in model.unit_sliders()}
    assert set(sliders) == {str(u.number) for u in load_library()}
    assert sliders["6"] == sliders["12"] == 1.0 and sliders["4"] == 0.0
    before = model.editor.controls
    assert model.set_unit("12", 0.0)
    points = model.landmarks()
    want = with_units(load_preset("happy"), ["12:0"]).place(points, use_detail=False).controls
    assert _rows(model.editor.controls) == _rows(want)
    assert model.units["12"] == 0.0 and model.document.preset.units == ("6", "12:0")
    assert model.undo() and _rows(model.editor.controls) == _rows(before)
    units = hopper_model(tmp_path, preset="sad", action_units=("43", "R12:0.5"))
    assert units.units == {"1": 1.0, "4": 1.0, "15": 1.0, "17": 0.6, "43": 1.0, "R12": 0.5}
    assert [k for k, _, _ in units.unit_sliders()][-1] == "R12"  # one-sided keys last
    alone = hopper_model(tmp_path, action_units=("46",))
    assert alone.document.preset.name == "AU46" and len(alone.editor.controls) > 0
    assert not alone.set_unit("13", 0.5) and alone.messages[-1][0] == "error"

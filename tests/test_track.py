"""Tracking faces through frames and smoothing their landmarks (elasticgl.face.track)."""

from __future__ import annotations

import numpy as np
import pytest

from elasticgl.face.frame import Similarity, interocular_distance
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.face.track import (
    CutDetector,
    FaceTracker,
    OneEuro,
    StreamSmoother,
    one_euro,
    smooth_zero_phase,
)

FPS = 30.0


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _turn_series(rng: np.random.Generator, noise_iod: float = 0.015):
    """A face still for 30 frames, then a fast turn (a shift of one IOD and a roll of 20
    degrees in 8 frames: peak speed 5.6 IOD/s), then still: truth and noisy landmarks."""
    base = sample_landmarks("hopper")
    iod = interocular_distance(base)
    n = 90
    u = _smoothstep((np.arange(n) - 30) / 8.0)
    centre = base.mean(axis=0)
    truth = np.stack(
        [
            Similarity(1.0, np.radians(20.0) * k, (iod * k, 0.0)).apply(base - centre) + centre
            for k in u
        ]
    )
    noisy = truth + rng.normal(0.0, noise_iod * iod, truth.shape)
    return truth, noisy, np.arange(n) / FPS, iod


def _lag_frames(smoothed: np.ndarray, truth: np.ndarray, window: slice) -> float:
    """The time shift (frames; > 0: behind) that best aligns ``smoothed`` with ``truth``
    over ``window``, by least squares over shifts in steps of 0.05 frame."""
    n = len(truth)
    frames = np.arange(n, dtype=float)
    flat = truth.reshape(n, -1)
    best = (np.inf, 0.0)
    for shift in np.arange(-4.0, 4.0001, 0.05):
        moved = np.stack([np.interp(frames - shift, frames, col) for col in flat.T], axis=1)
        err = float(np.sum((smoothed.reshape(n, -1)[window] - moved[window]) ** 2))
        best = min(best, (err, float(shift)))
    return best[1]


def _jitter(series: np.ndarray, window: slice) -> float:
    """Frame-to-frame RMS change of the points over ``window``."""
    return float(np.sqrt(np.mean(np.diff(series[window], axis=0) ** 2)))


@pytest.mark.parametrize("kind", ["live", "file"])
def test_a_fast_turn_is_followed_within_a_frame_and_a_still_face_held(rng, kind):
    truth, noisy, times, iod = _turn_series(rng)
    smoothed = one_euro(noisy, times) if kind == "live" else smooth_zero_phase(noisy, times)
    moving = slice(26, 46)
    lag = _lag_frames(smoothed, truth, moving)
    if kind == "live":  # causal: it can only be behind, and by less than a frame
        assert 0.0 <= lag <= 1.0, lag
    else:  # zero phase
        assert abs(lag) <= 0.25, lag
    # the unsmoothed points have no lag: the measure itself is right
    assert abs(_lag_frames(noisy, truth, moving)) <= 0.1
    # a late filter is caught by the measure (the points of three frames before)
    late = np.concatenate([noisy[:3], noisy[:-3]])
    assert 2.5 <= _lag_frames(late, truth, moving) <= 3.5
    # still: the frame-to-frame jitter falls at least 6 times (file: 15 times)
    for still in (slice(5, 28), slice(55, 90)):
        ratio = _jitter(smoothed, still) / _jitter(noisy, still)
        assert ratio < (1 / 6 if kind == "live" else 1 / 15), (still, ratio)
    # and the smoothed face is where the true face is, to a few hundredths of an IOD
    assert np.abs(smoothed - truth)[moving].max() < 0.08 * iod


def test_the_filter_passes_a_constant_and_starts_on_the_first_sample():
    f = OneEuro(scale=10.0)
    x = np.full((68, 2), 5.0)
    for k in range(10):
        np.testing.assert_allclose(f(x, k / FPS), x)
    f.reset()
    np.testing.assert_array_equal(f(x + 3, 1.0), x + 3)
    with pytest.raises(ValueError, match="increase"):
        f(x, 1.0)
    with pytest.raises(ValueError, match="min_cutoff"):
        OneEuro(min_cutoff=0.0)


def test_zero_phase_keeps_a_steady_motion_where_it_is(rng):
    base = sample_landmarks("hopper")
    n = 40
    times = np.arange(n) / FPS
    truth = base[None] + np.arange(n)[:, None, None] * np.array([1.5, -0.5])
    out = smooth_zero_phase(truth, times)
    # a constant velocity is followed with no lag in the middle of the series
    np.testing.assert_allclose(out[10:30], truth[10:30], atol=0.05)


def _streamed(series: np.ndarray, times: np.ndarray, lookahead: int) -> np.ndarray:
    """``series`` through a :class:`StreamSmoother`: each sample final ``lookahead`` later."""
    smoother = StreamSmoother(lookahead)
    out: list[np.ndarray] = []
    for n, (points, t) in enumerate(zip(series, times, strict=True), start=1):
        out += smoother.push(points, t)
        assert len(out) == max(0, n - lookahead) and smoother.pending == n - len(out)
    return np.stack(out + smoother.finish())


def test_the_streamed_smoother_is_the_zero_phase_one_with_its_look_ahead(rng):
    """A series no longer than the look-ahead is smoothed exactly as the whole-series pass
    does; a longer one (the fast turn, noise 0.015 IOD) with the command's look-ahead
    (LOOKAHEAD_SECONDS) stays within 0.001 IOD of it (measured 1e-4; 0.003 with one
    second, at the first frame), as near the truth, with no lag."""
    from elasticgl.jobs.clip_plan import LOOKAHEAD_SECONDS

    truth, noisy, times, iod = _turn_series(rng)
    whole = smooth_zero_phase(noisy, times)
    short = _streamed(noisy[:20], times[:20], 20)
    np.testing.assert_allclose(short, smooth_zero_phase(noisy[:20], times[:20]), atol=1e-9)
    streamed = _streamed(noisy, times, round(LOOKAHEAD_SECONDS * FPS))
    assert streamed.shape == whole.shape
    assert np.abs(streamed - whole).max() < 0.001 * iod
    assert np.abs(streamed - truth).max() < np.abs(whole - truth).max() + 0.001 * iod
    assert abs(_lag_frames(streamed, truth, slice(26, 46))) <= 0.25
    # a look-ahead of one frame would not do: the measure sees the difference
    assert np.abs(_streamed(noisy, times, 1) - whole).max() > 0.01 * iod


def test_the_cut_detector_sees_cuts_not_noise_or_small_motion(rng):
    from elasticgl.io.images import read_image
    from elasticgl.resources import data_dir

    a = read_image(data_dir() / "hopper.jpg")[:256, :256]
    b = read_image(data_dir() / "astronaut.png")[:256, :256]
    cuts = CutDetector()
    assert cuts(a)  # the first frame starts a shot
    noisy = np.clip(a + rng.normal(0, 4, a.shape), 0, 255).astype(np.uint8)
    assert not cuts(noisy)
    assert not cuts(np.roll(a, 6, axis=1))  # a pan of 6 px
    assert cuts(b)
    assert not cuts(b)


class _FakeDetector:
    """Finds the faces it is told; predicts the points it is told, counting the calls."""

    def __init__(self, faces):
        self.faces = faces  # list of (points, box)
        self.next_points = None
        self.searches = 0
        self.predictions = []

    def detect(self, image, *, upsample=None):
        self.searches += 1
        return list(self.faces)

    def predict(self, image, box):
        self.predictions.append(box)
        return self.next_points


def _box_of(points):
    x0, y0 = points.min(axis=0)
    x1, y1 = points.max(axis=0)
    return (int(x0), int(y0), int(x1), int(y1))


def test_the_tracker_searches_only_on_the_first_frame_a_cut_and_a_loss():
    base = sample_landmarks("hopper")
    frame = np.full((600, 512, 3), 100, np.uint8)
    det = _FakeDetector([(base, _box_of(base))])
    tracker = FaceTracker(det, anchor_every=0)
    faces = tracker(frame)
    assert det.searches == 1 and faces[0].detected and len(faces) == 1
    # the next frames: the predictor alone; a face that moves a little stays in the
    # detector's own box, one that moves further takes its box along
    iod = interocular_distance(base)
    for k in range(1, 60):
        shift = 3.0 if k < 20 else 3.0 + min(k - 20, 10) * 2.0  # 3 px, then 23 px
        det.next_points = base + np.array([shift, 0.0])
        faces = tracker(frame)
        assert det.searches == 1 and not faces[0].detected
        np.testing.assert_array_equal(faces[0].points, det.next_points)
        if k < 20:
            assert det.predictions[-1] == _box_of(base)
    first, last = det.predictions[0], det.predictions[-1]
    assert first == _box_of(base)  # the first prediction is in the detector's own box
    assert abs(last[0] - first[0] - 23) <= 0.1 * iod and last[1] == first[1]
    assert last[2] - last[0] == first[2] - first[0]  # a shift: the same size
    track = faces[0].track
    # a lost face (the predictor's points no longer the face moved): a search, a new track
    det.next_points = base * np.array([1.0, 1.6])
    faces = tracker(frame)
    assert det.searches == 2 and tracker.stats.lost == 1 and faces[0].track != track
    # a cut: a search at once, without predicting
    det.next_points = base
    predicted = len(det.predictions)
    faces = tracker(np.full((600, 512, 3), 240, np.uint8))
    assert det.searches == 3 and tracker.stats.cuts == 1 and len(det.predictions) == predicted
    # no face found: counted, and searched again on the next frame
    det.faces = []
    assert tracker(np.full((600, 512, 3), 10, np.uint8)) == []
    assert tracker(np.full((600, 512, 3), 10, np.uint8)) == []
    assert det.searches == 5 and tracker.stats.no_face == 2


class _BoxBoundPredictor(_FakeDetector):
    """A predictor whose points follow its box, as dlib's do: the face laid into the box
    it is given, plus jitter (2 % of the IOD)."""

    def __init__(self, base, rng):
        super().__init__([(base, _box_of(base))])
        self.base, self.rng = base, rng
        self.box0 = _box_of(base)

    def predict(self, image, box):
        self.predictions.append(box)
        scale = (box[2] - box[0]) / (self.box0[2] - self.box0[0])
        c0 = np.array([self.box0[0] + self.box0[2], self.box0[1] + self.box0[3]]) / 2
        c = np.array([box[0] + box[2], box[1] + box[3]]) / 2
        iod = interocular_distance(self.base)
        return (self.base - c0) * scale + c + self.rng.normal(0, 0.02 * iod, self.base.shape)


def test_the_box_of_a_still_face_does_not_wander(rng):
    base = sample_landmarks("hopper")
    det = _BoxBoundPredictor(base, rng)
    tracker = FaceTracker(det, anchor_every=0)
    frame = np.full((600, 512, 3), 100, np.uint8)
    for _ in range(300):
        tracker(frame)
    widths = np.array([b[2] - b[0] for b in det.predictions], float)
    centres = np.array([(b[0] + b[2]) / 2 for b in det.predictions])
    w0 = widths[0]
    # a box made from each frame's raw points random-walks (here by 30 % of its width
    # in 300 frames); carried by the filtered points it stays within 1 %
    assert np.abs(widths / w0 - 1).max() < 0.03, np.abs(widths / w0 - 1).max()
    assert np.abs(centres - centres[0]).max() < 0.06 * w0
    assert tracker.stats.searches == 1 and tracker.stats.lost == 0


def test_the_tracker_picks_a_face_or_follows_all():
    base = sample_landmarks("hopper")
    small = (base - base.mean(axis=0)) * 0.5 + (100.0, 100.0)
    faces = [(base, _box_of(base)), (small, _box_of(small))]
    frame = np.zeros((600, 512, 3), np.uint8)
    one = FaceTracker(_FakeDetector(faces), face=1)
    (got,) = one(frame)
    np.testing.assert_array_equal(got.points, small)
    every = FaceTracker(_FakeDetector(faces), face="all")
    assert [f.points.shape for f in every(frame)] == [(68, 2), (68, 2)]
    assert FaceTracker(_FakeDetector(faces), face=2)(frame) == []
    with pytest.raises(ValueError, match="face"):
        FaceTracker(_FakeDetector(faces), face=-1)


def test_dlib_follows_a_moving_face_with_one_search():
    pytest.importorskip("dlib", reason="dlib is not installed (the elasticgl[landmarks] extra)")
    from elasticgl.face.landmarks import detector_available
    from elasticgl.face.track import DlibDetector
    from elasticgl.io.images import read_image
    from elasticgl.resources import data_dir

    if not detector_available():
        pytest.skip("the landmark model is not installed")
    image = read_image(data_dir() / "hopper.jpg")
    detector = DlibDetector()
    tracker = FaceTracker(detector)
    truth = sample_landmarks("hopper")
    for k in range(6):
        shifted = np.roll(image, 3 * k, axis=1)
        (face,) = tracker(shifted)
        moved = truth + np.array([3.0 * k, 0.0])
        iod = interocular_distance(moved)
        assert np.sqrt(np.mean(np.sum((face.points - moved) ** 2, axis=1))) < 0.06 * iod
    assert tracker.stats.searches == 1 and detector.predictions == 6

from __future__ import annotations

import math

import numpy as np
import pytest

from elasticgl.errors import UserError
from elasticgl.io.timeline import (
    EASINGS,
    Key,
    Timeline,
    get_easing,
    load_timeline,
)

# --- easing curves -------------------------------------------------------------------------

KNOWN = {
    #              0    0.25       0.5   0.75       1
    "linear": (0.0, 0.25, 0.5, 0.75, 1.0),
    "smoothstep": (0.0, 0.15625, 0.5, 0.84375, 1.0),
    "ease-in": (0.0, 0.015625, 0.125, 0.421875, 1.0),
    "ease-out": (0.0, 0.578125, 0.875, 0.984375, 1.0),
    "ease-in-out": (0.0, 0.0625, 0.5, 0.9375, 1.0),
}


def test_registry_names():
    assert list(EASINGS) == ["linear", "smoothstep", "ease-in", "ease-out", "ease-in-out"]


@pytest.mark.parametrize("name", list(KNOWN))
def test_easing_known_values_exactly(name):
    f = EASINGS[name]
    for t, want in zip((0.0, 0.25, 0.5, 0.75, 1.0), KNOWN[name], strict=True):
        got = f(t)
        assert isinstance(got, float)
        assert got == want, (name, t, got)


@pytest.mark.parametrize("name", list(KNOWN))
def test_easing_monotonic_and_in_range(name):
    t = np.linspace(0.0, 1.0, 1001)
    v = EASINGS[name](t)
    assert isinstance(v, np.ndarray) and v.shape == t.shape
    assert np.all(np.diff(v) >= 0)
    assert v.min() >= 0.0 and v.max() <= 1.0
    # scalar and array forms agree; inputs outside [0, 1] are clipped
    assert [EASINGS[name](x) for x in t[::100]] == list(v[::100])
    assert EASINGS[name](-0.5) == 0.0 and EASINGS[name](1.5) == 1.0


def test_ease_in_out_is_continuous_at_half():
    f = EASINGS["ease-in-out"]
    assert abs(f(0.5 - 1e-9) - f(0.5)) < 1e-8


def test_unknown_ease_lists_the_names():
    with pytest.raises(UserError, match=r"unknown ease 'bouncy' \(allowed: linear, smoothstep"):
        get_easing("bouncy")


# --- keys ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"t": -1, "preset": "happy"}, "t must be a finite number of seconds >= 0"),
        ({"t": math.inf, "preset": "happy"}, "t must be a finite"),
        ({"t": "1", "preset": "happy"}, "t must be a number"),
        ({"t": True, "preset": "happy"}, "t must be a number"),
        ({"t": 1, "preset": ""}, "preset must be a non-empty string"),
        ({"t": 1, "preset": 3}, "preset must be a non-empty string"),
        ({"t": 1, "preset": "a", "intensity": math.nan}, "intensity must be a finite number"),
        ({"t": 1, "preset": "a", "intensity": "x"}, "intensity must be a number"),
        ({"t": 1, "preset": "a", "ease": "snap"}, "unknown ease 'snap'"),
    ],
)
def test_key_validation(kwargs, message):
    with pytest.raises(UserError, match=message):
        Key(**kwargs)


def test_key_is_frozen_and_normalised():
    k = Key(1, "happy", 2)
    assert k.t == 1.0 and isinstance(k.t, float) and isinstance(k.intensity, float)
    assert k.ease == "smoothstep"
    with pytest.raises(AttributeError):
        k.t = 2.0  # type: ignore[misc]


# --- timelines -----------------------------------------------------------------------------


def test_implicit_neutral_and_sorting():
    tl = Timeline([Key(2, "sad"), Key(1, "happy")])
    assert [k.preset for k in tl.keys] == ["neutral", "happy", "sad"]
    assert [k.t for k in tl.keys] == [0.0, 1.0, 2.0]
    assert tl.presets == ("neutral", "happy", "sad")
    assert tl.duration == 2.0


def test_explicit_first_key_at_zero_is_kept():
    tl = Timeline([Key(0, "happy", 0.5), Key(1, "sad")])
    assert [k.preset for k in tl.keys] == ["happy", "sad"]
    assert tl.weights(0) == {"happy": 0.5, "sad": 0.0}


@pytest.mark.parametrize(
    ("keys", "kwargs", "message"),
    [
        ([], {}, "at least one key"),
        ([Key(1, "a"), Key(1, "b")], {}, r"two keys at t = 1.0"),
        ([Key(0, "a")], {}, "lasts 0 s"),
        ([Key(1, "a")], {"hold": -1}, "hold must be"),
        ([Key(1, "a")], {"hold": math.nan}, "hold must be"),
        (
            [Key(1, "a")],
            {"loop": "bounce"},
            r"unknown loop 'bounce' \(allowed: once, loop, ping-pong\)",
        ),
        ([Key(1, "a")], {"fps": 0}, "fps must be"),
    ],
)
def test_timeline_errors(keys, kwargs, message):
    with pytest.raises(UserError, match=message):
        Timeline(keys, **kwargs)


def test_timeline_rejects_non_keys():
    with pytest.raises(TypeError):
        Timeline([(1, "happy")])  # type: ignore[list-item]


def test_single_key_with_hold_is_a_still():
    tl = Timeline([Key(0, "happy")], hold=2)
    assert tl.duration == 2.0
    assert tl.weights(1.0) == {"happy": 1.0}


def test_weights_at_keys_and_between():
    tl = Timeline([Key(2, "happy", 1.0, "linear"), Key(4, "sad", 0.5, "smoothstep")])
    assert tl.weights(0) == {"neutral": 1.0, "happy": 0.0, "sad": 0.0}
    assert tl.weights(0.5) == {"neutral": 0.75, "happy": 0.25, "sad": 0.0}
    assert tl.weights(1) == {"neutral": 0.5, "happy": 0.5, "sad": 0.0}
    assert tl.weights(2) == {"neutral": 0.0, "happy": 1.0, "sad": 0.0}
    # smoothstep(0.25) = 0.15625 towards sad at intensity 0.5
    w = tl.weights(2.5)
    assert w == {"neutral": 0.0, "happy": 1.0 - 0.15625, "sad": 0.15625 * 0.5}
    assert tl.weights(3) == {"neutral": 0.0, "happy": 0.5, "sad": 0.25}
    assert tl.weights(4) == {"neutral": 0.0, "happy": 0.0, "sad": 0.5}
    # 'once' clamps outside [0, duration]
    assert tl.weights(-1) == tl.weights(0)
    assert tl.weights(100) == tl.weights(4)


def test_weights_sum_to_one_with_unit_intensities():
    tl = Timeline([Key(1, "happy"), Key(2, "sad", ease="ease-in-out"), Key(3, "neutral")])
    for t in np.linspace(0, 3, 61):
        assert sum(tl.weights(t).values()) == pytest.approx(1.0)


def test_same_preset_on_both_sides_is_summed():
    tl = Timeline([Key(0, "happy", 0.2), Key(1, "happy", 1.0, "linear")])
    assert tl.weights(0.5) == {"happy": pytest.approx(0.6)}


def test_intensity_moves_monotonically_into_the_expression():
    tl = Timeline([Key(1.5, "happy", ease="ease-out")])
    values = [tl.weights(t)["happy"] for t in np.linspace(0, 1.5, 31)]
    assert values[0] == 0.0 and values[-1] == 1.0
    assert np.all(np.diff(values) >= 0)


def test_hold_and_once():
    tl = Timeline([Key(1, "happy", ease="linear")], hold=0.5)
    assert tl.duration == 1.5
    assert tl.weights(1.25)["happy"] == 1.0
    assert tl.weights(1.5)["happy"] == 1.0


def test_loop_is_periodic_and_jumps_back():
    tl = Timeline([Key(1, "happy", ease="linear")], hold=0.5, loop="loop")
    assert tl.duration == 1.5
    for t in np.linspace(0, 1.5, 16):
        assert tl.weights(t) == pytest.approx(tl.weights(t + 1.5))
        assert tl.weights(t) == pytest.approx(tl.weights(t + 3 * 1.5))
    assert tl.weights(1.4)["happy"] == 1.0  # in the hold
    assert tl.weights(1.5)["happy"] == 0.0  # next period starts


def test_ping_pong_is_periodic_and_symmetric():
    tl = Timeline([Key(1, "happy", ease="ease-in")], hold=0.25, loop="ping-pong")
    assert tl.duration == 2.5  # forward 1 + hold 0.25 + back 1 + hold 0.25
    for t in np.linspace(0, 2.25, 26):
        assert tl.weights(t) == pytest.approx(tl.weights(t + 2.5))
        # backward is the time reverse of forward, mirrored about T + hold / 2
        assert tl.weights(t)["happy"] == pytest.approx(tl.weights(2.25 - t)["happy"])
    assert tl.weights(1.1)["happy"] == 1.0  # hold at the far end
    assert tl.weights(1.25)["happy"] == 1.0
    assert tl.weights(1.75)["happy"] == pytest.approx(0.125)  # ease-in(0.5), reversed
    assert tl.weights(2.4)["happy"] == 0.0  # hold at the start


# --- frames --------------------------------------------------------------------------------


def test_frame_times_once_includes_both_ends():
    tl = Timeline([Key(2, "happy")])
    times = tl.frame_times(24)
    assert len(times) == 48 and times.dtype == np.float64
    assert times[0] == 0.0 and times[-1] == 2.0
    assert np.allclose(np.diff(times), 2.0 / 47)
    assert tl.weights(times[0])["happy"] == 0.0
    assert tl.weights(times[-1])["happy"] == 1.0


@pytest.mark.parametrize("loop", ["loop", "ping-pong"])
def test_frame_times_loops_leave_out_the_wraparound_frame(loop):
    tl = Timeline([Key(1, "happy")], loop=loop)
    times = tl.frame_times(10)
    n = round(tl.duration * 10)
    assert len(times) == n
    assert np.allclose(times, np.arange(n) / 10)
    assert times[-1] < tl.duration


@pytest.mark.parametrize(
    ("duration", "fps", "n"), [(2.0, 30, 60), (1.05, 10, 11), (1.04, 10, 10), (0.01, 10, 2)]
)
def test_frame_count_rounds_half_up_and_is_at_least_two(duration, fps, n):
    tl = Timeline([Key(duration, "happy")])
    assert tl.frame_count(fps) == n
    assert len(tl.frame_times(fps)) == n


@pytest.mark.parametrize("fps", [0, -1, math.nan, math.inf, "30"])
def test_frame_times_bad_fps(fps):
    with pytest.raises(UserError, match="fps must be"):
        Timeline([Key(1, "a")]).frame_times(fps)


# --- from_presets --------------------------------------------------------------------------


def test_from_presets_single():
    tl = Timeline.from_presets(["happy"], duration=2.0)
    assert tl == Timeline([Key(0, "neutral"), Key(2, "happy")])
    assert tl.duration == 2.0


def test_from_presets_several_evenly_spaced():
    tl = Timeline.from_presets(
        ["happy", "sad", "surprised"], duration=4.0, hold=1.0, ease="linear", intensity=0.8
    )
    assert [(k.t, k.preset, k.intensity, k.ease) for k in tl.keys[1:]] == [
        (1.0, "happy", 0.8, "linear"),
        (2.0, "sad", 0.8, "linear"),
        (3.0, "surprised", 0.8, "linear"),
    ]
    assert tl.keys[0] == Key(0, "neutral")
    assert tl.hold == 1.0 and tl.duration == 4.0


def test_from_presets_ping_pong_duration_is_the_round_trip():
    tl = Timeline.from_presets(["happy"], duration=3.0, hold=0.5, loop="ping-pong")
    assert tl.keys[-1].t == 1.0
    assert tl.duration == 3.0
    assert tl.weights(1.5)["happy"] == 1.0 and tl.weights(2.99)["neutral"] == 1.0


@pytest.mark.parametrize(
    ("presets", "kwargs", "message"),
    [
        ([], {"duration": 1}, "at least one preset"),
        ([""], {"duration": 1}, "preset must be"),
        (["happy"], {"duration": 0}, "duration must be"),
        (["happy"], {"duration": -2}, "duration must be"),
        (["happy"], {"duration": math.nan}, "duration must be"),
        (["happy"], {"duration": 1, "hold": 1}, "under the duration"),
        (["happy"], {"duration": 2, "hold": 1, "loop": "ping-pong"}, "under half the duration"),
        (["happy"], {"duration": 1, "ease": "nope"}, "unknown ease"),
        (["happy"], {"duration": 1, "loop": "nope"}, "unknown loop"),
    ],
)
def test_from_presets_errors(presets, kwargs, message):
    with pytest.raises(UserError, match=message):
        Timeline.from_presets(presets, **kwargs)


# --- timeline files ------------------------------------------------------------------------


def write(tmp_path, text, name="t.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


GOOD = """\
version = 1
loop = "ping-pong"
hold = 0.5
fps = 25

[[key]]
t = 1
preset = "happy"
intensity = 0.8
ease = "ease-out"

[[key]]
t = 2.5
preset = "sad"
"""


def test_load_timeline(tmp_path):
    tl = load_timeline(write(tmp_path, GOOD))
    assert tl.keys == (
        Key(0, "neutral"),
        Key(1.0, "happy", 0.8, "ease-out"),
        Key(2.5, "sad", 1.0, "smoothstep"),
    )
    assert (tl.loop, tl.hold, tl.fps) == ("ping-pong", 0.5, 25.0)
    assert tl.duration == 6.0


def test_load_timeline_duration_sets_the_hold(tmp_path):
    keys = '[[key]]\nt = 0\npreset = "happy"\n[[key]]\nt = 2\npreset = "sad"\n'
    tl = load_timeline(write(tmp_path, "version = 1\nduration = 3\n" + keys))
    assert tl.hold == 1.0 and tl.duration == 3.0 and tl.keys[0].preset == "happy"
    text = 'version = 1\nloop = "ping-pong"\nduration = 5\n' + keys
    pp = load_timeline(write(tmp_path, text, "pp.toml"))
    assert pp.end == 2.0 and pp.hold == 0.5 and pp.duration == 5.0


KEY = '[[key]]\nt = 1\npreset = "happy"\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("version = 1\n[[key]\n", r"invalid TOML: .*line 2"),
        ("version = 1\nloop = \n", r"invalid TOML: .*line 2"),
        (
            "version = 1\ncolour = 3\n" + KEY,
            r"unknown field 'colour' \(allowed: duration, fps, hold",
        ),
        (
            "version = 1\n" + KEY + "speed = 2\n",
            r"unknown field 'speed' in \[\[key\]\] #1 \(allowed: ease",
        ),
        (KEY, "missing version = 1"),
        ('version = "1"\n' + KEY, "version must be 1"),
        ("version = 2\n" + KEY, "version must be 1"),
        ("version = 1\n", "no keys"),
        ("version = 1\nkey = 3\n", "key must be an array of tables"),
        ("version = 1\n[key]\nt = 1\npreset = 'a'\n", "key must be an array of tables"),
        ("version = 1\n[[key]]\npreset = 'a'\n", r"\[\[key\]\] #1: missing t"),
        ("version = 1\n[[key]]\nt = 1\n", r"\[\[key\]\] #1: missing preset"),
        ("version = 1\n[[key]]\nt = 'soon'\npreset = 'a'\n", r"#1: t must be a number \(got str"),
        ("version = 1\n[[key]]\nt = 1\npreset = 7\n", r"#1: preset must be a string \(got int"),
        ("version = 1\n[[key]]\nt = 1\npreset = 'a'\nease = 1\n", "#1: ease must be a string"),
        (
            "version = 1\n[[key]]\nt = 1\npreset = 'a'\nintensity = 'x'\n",
            "intensity must be a number",
        ),
        ("version = 1\nloop = 1\n" + KEY, "loop must be a string"),
        ("version = 1\nhold = 'x'\n" + KEY, "hold must be a number"),
        ("version = 1\nfps = 'x'\n" + KEY, "fps must be a number"),
        ("version = 1\nfps = 0\n" + KEY, "fps must be a finite number > 0"),
        ("version = 1\nhold = -1\n" + KEY, "hold must be"),
        (
            "version = 1\n[[key]]\nt = -1\npreset = 'a'\n",
            r"#1: t must be a finite number of seconds >= 0",
        ),
        (
            "version = 1\n" + KEY + "[[key]]\nt = 0.5\npreset = 'b'\n",
            r"#2: t = 0.5 is not after .* t = 1.0",
        ),
        ("version = 1\n" + KEY + "[[key]]\nt = 1\npreset = 'b'\n", r"#2: t = 1.0 is not after"),
        (
            "version = 1\n[[key]]\nt = 1\npreset = 'a'\nintensity = nan\n",
            "intensity must be a finite",
        ),
        (
            "version = 1\n[[key]]\nt = 1\npreset = 'a'\nintensity = inf\n",
            "intensity must be a finite",
        ),
        (
            "version = 1\n[[key]]\nt = 1\npreset = 'a'\nease = 'wobble'\n",
            r"#1: unknown ease 'wobble' \(allowed",
        ),
        (
            "version = 1\nloop = 'forever'\n" + KEY,
            r"unknown loop 'forever' \(allowed: once, loop, ping-pong\)",
        ),
        ("version = 1\nhold = 1\nduration = 3\n" + KEY, "hold or duration, not both"),
        ("version = 1\nduration = 0.5\n" + KEY, r"duration \(0.5 s\) ends before the last key"),
        ("version = 1\nduration = 0\n" + KEY, "duration must be"),
        ("version = 1\n[[key]]\nt = 0\npreset = 'a'\n", "lasts 0 s"),
    ],
)
def test_load_timeline_errors(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(UserError, match=message) as info:
        load_timeline(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ")
    assert "\n" not in msg


def test_load_timeline_missing_file_and_folder(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        load_timeline(tmp_path / "nope.toml")
    with pytest.raises(UserError, match="is a folder"):
        load_timeline(tmp_path)


def test_load_timeline_not_utf8(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"version = 1\n# \xff\xfe\n")
    with pytest.raises(UserError, match=str(path)):
        load_timeline(path)


def test_opening_is_a_key_field_eased_like_the_weights(tmp_path):
    """A key's ``opening`` (default 1) scales the mouth on top of the weights."""
    path = tmp_path / "t.toml"
    path.write_text(
        'version = 1\n[[key]]\nt = 0\npreset = "surprise"\nopening = 0\n'
        '[[key]]\nt = 2\npreset = "surprise"\nopening = 1.5\nease = "linear"\n'
    )
    tl = load_timeline(path)
    assert [k.opening for k in tl.keys] == [0.0, 1.5]
    assert tl.opening(0.0) == 0.0 and tl.opening(1.0) == pytest.approx(0.75)
    assert tl.opening(2.0) == 1.5
    assert Timeline([Key(1, "happy")]).opening(0.5) == 1.0  # keys that name none
    with pytest.raises(
        UserError, match=r"t\.toml: \[\[key\]\] #1: opening must be a number in \[0, 2\]"
    ):
        path.write_text('version = 1\n[[key]]\nt = 1\npreset = "happy"\nopening = 3\n')
        load_timeline(path)

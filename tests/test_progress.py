from __future__ import annotations

import io

import pytest

from elasticgl.io.progress import ProgressBar, format_duration


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_disabled_by_default_when_not_a_tty():
    out = io.StringIO()
    with ProgressBar(10, label="x", stream=out) as bar:
        for _ in range(10):
            bar.update()
    assert out.getvalue() == ""
    assert bar.count == 10


def test_enabled_by_default_on_a_tty():
    out = FakeTTY()
    with ProgressBar(3, stream=out) as bar:
        bar.update(3)
    assert out.getvalue().endswith("\n")
    assert "3/3 frames" in out.getvalue()


def test_line_format():
    out, clock = io.StringIO(), FakeClock()
    bar = ProgressBar(48, label="happy.mp4", stream=out, enabled=True, clock=clock)
    clock.now = 4.0
    bar.update(12)  # 3.0 fps, 36 left: 12 s
    last = out.getvalue().split("\r")[-1]
    assert last == "happy.mp4 [#####...............] 12/48 frames 3.0 fps ETA 0:12"
    bar.close()


def test_final_line_and_newline():
    out, clock = io.StringIO(), FakeClock()
    with ProgressBar(4, label="a", stream=out, enabled=True, clock=clock) as bar:
        for _ in range(4):
            clock.now += 0.5
            bar.update()
    text = out.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1
    assert text.split("\r")[-1].rstrip() == "a [####################] 4/4 frames 2.0 fps in 0:02"


def test_throttled_to_min_interval():
    out, clock = io.StringIO(), FakeClock()
    bar = ProgressBar(1000, stream=out, enabled=True, clock=clock, min_interval=0.1)
    for _ in range(500):  # all at the same instant: only the first draws
        bar.update()
    assert out.getvalue().count("\r") == 1
    for _ in range(499):  # one every 0.01 s for 4.99 s: about 10 redraws a second
        clock.now += 0.01
        bar.update()
    redraws = out.getvalue().count("\r")
    assert 46 <= redraws <= 52
    clock.now += 0.001
    bar.update()  # the last step always draws
    assert out.getvalue().count("\r") == redraws + 1
    assert out.getvalue().split("\r")[-1].startswith("[####################] 1000/1000")
    bar.close()


def test_shorter_line_clears_the_previous_one():
    out, clock = io.StringIO(), FakeClock()
    bar = ProgressBar(None, stream=out, enabled=True, clock=clock, min_interval=0)
    clock.now = 1.0
    bar.update(1000)
    long_line = out.getvalue().split("\r")[-1]
    clock.now = 1000.0
    bar.update(1)
    short = out.getvalue().split("\r")[-1]
    assert len(short) >= len(long_line)
    assert short.startswith("1001 frames 1.0 fps")


def test_exception_still_ends_the_line():
    out = io.StringIO()
    with pytest.raises(RuntimeError), ProgressBar(10, stream=out, enabled=True) as bar:
        bar.update()
        raise RuntimeError("boom")
    assert out.getvalue().endswith("\n")


def test_unknown_total_has_no_bar_or_eta():
    out, clock = io.StringIO(), FakeClock()
    bar = ProgressBar(None, stream=out, enabled=True, clock=clock)
    clock.now = 2.0
    bar.update(5)
    assert out.getvalue().split("\r")[-1] == "5 frames 2.5 fps"


def test_close_is_idempotent_and_update_after_close_fails():
    out = io.StringIO()
    bar = ProgressBar(2, stream=out, enabled=True)
    bar.close()
    bar.close()
    assert out.getvalue().count("\n") == 1
    with pytest.raises(ValueError):
        bar.update()


@pytest.mark.parametrize(
    ("seconds", "text"),
    [
        (0, "0:00"),
        (11, "0:11"),
        (59.6, "1:00"),
        (3725, "1:02:05"),
        (float("nan"), "-:--"),
        (-1, "-:--"),
    ],
)
def test_format_duration(seconds, text):
    assert format_duration(seconds) == text

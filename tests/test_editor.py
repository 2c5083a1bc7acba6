"""The preview window's editing model, without a window."""

from __future__ import annotations

import math

import pytest

from elasticgl.core.controls import ControlVector
from elasticgl.apps.preview.editor import (
    D0_STEP,
    POINT,
    RING,
    SIGMA_STEP,
    TIP,
    Editor,
    Letterbox,
    handle_position,
    hit_test,
)


def two() -> list[ControlVector]:
    return [
        ControlVector(100.0, 100.0, 10.0, 6.0, angle=0.0),
        ControlVector(200.0, 150.0, 20.0, 4.0, angle=90.0, sigma_q=10.0),
    ]


def test_letterbox_fits_keeps_aspect_and_round_trips():
    box = Letterbox.fit((512, 600), (0, 0, 800, 600))  # height-limited
    assert (box.width, box.height) == (512, 600)
    assert box.x == 144 and box.y == 0
    box = Letterbox.fit((400, 200), (10, 20, 200, 300))  # width-limited, centred vertically
    assert (box.width, box.height) == (200, 100)
    assert (box.x, box.y) == (10, 120)
    assert box.scale == (0.5, 0.5)
    x, y = box.to_image(*box.to_framebuffer(123.25, 45.5))
    assert (x, y) == pytest.approx((123.25, 45.5))
    assert box.to_framebuffer(0, 0) == (10, 120)
    assert box.contains(10, 120) and not box.contains(9.9, 120) and not box.contains(210, 150)
    assert box.gl_viewport(400) == (10, 400 - 120 - 100, 200, 100)


def test_handle_keeps_a_minimum_length():
    c = ControlVector(10, 10, 8, 2, angle=90)  # up: -y in image coordinates
    assert handle_position(c) == pytest.approx((10, 8))
    assert handle_position(c, 12) == pytest.approx((10, -2))
    zero = ControlVector(10, 10, 8, 0, angle=0)
    assert handle_position(zero) == pytest.approx((18, 10))


def test_hit_test_points_tips_rings_and_misses():
    controls = two()
    hit = hit_test(controls, 101, 100, tolerance=3)
    assert (hit.index, hit.part) == (0, POINT)
    hit = hit_test(controls, 106, 101, tolerance=3)  # tip at (106, 100)
    assert (hit.index, hit.part) == (0, TIP)
    hit = hit_test(controls, 200, 160, tolerance=3)  # inside the second ellipse
    assert (hit.index, hit.part) == (1, RING)
    # sigma_q = 10 across the direction (x here), sigma = 20 along it (y)
    assert hit_test(controls, 215, 150, tolerance=3) is None
    assert hit_test(controls, 200, 168, tolerance=3).part == RING
    assert hit_test(controls, 400, 400, tolerance=3) is None


def test_drag_red_point_moves_by_the_dragged_amount_and_is_one_undo_step():
    ed = Editor(two())
    hit = ed.press(101.0, 99.0, tolerance=4)
    assert hit.part == POINT and ed.selected == 0
    for k in range(1, 6):
        ed.move(101.0 + 3 * k, 99.0 - 2 * k)
    ed.release()
    c = ed.controls[0]
    assert (c.x, c.y) == pytest.approx((115.0, 90.0))  # grab offset kept: moved by (15, -10)
    assert c.angle == 0 and c.sigma == 10 and c.d0 == 6
    assert ed.controls[1] == two()[1]
    assert ed.undo() and ed.controls == tuple(two())
    assert not ed.can_undo
    assert ed.redo() and ed.controls[0].x == pytest.approx(115.0)


def test_drag_moves_toward_form_rigidly():
    ed = Editor([ControlVector(50, 50, 10, 5, toward=(60, 50))])
    ed.press(50, 50, tolerance=2)
    ed.move(55, 40)
    ed.release()
    c = ed.controls[0]
    assert (c.x, c.y, c.toward) == (55, 40, (65, 40))


def test_drag_green_point_turns_without_changing_d0():
    ed = Editor(two())
    hit = ed.press(106, 100, tolerance=2)
    assert hit.part == TIP
    ed.move(100, 94)  # straight up from P1 = (100, 100)
    ed.release()
    c = ed.controls[0]
    assert c.theta == pytest.approx(90.0)
    assert (c.x, c.y, c.d0, c.sigma) == (100, 100, 6, 10)
    ed.press(100, 94, tolerance=2)
    ed.move(94, 100)  # to the left
    ed.release()
    assert ed.controls[0].theta == pytest.approx(180.0)
    assert ed.undo() and ed.controls[0].theta == pytest.approx(90.0)


def test_press_on_nothing_deselects_and_does_not_change():
    ed = Editor(two())
    ed.press(100, 100, tolerance=2)
    ed.release()
    assert ed.selected == 0
    ed.press(400, 400, tolerance=2)
    assert ed.selected is None and ed.drag is None
    ed.move(10, 10)
    assert ed.revision == 0 and not ed.can_undo


def test_scroll_sigma_and_d0_merge_notches_into_one_step():
    ed = Editor(two())
    ed.scroll(200, 155, 1, tolerance=2)
    ed.scroll(200, 155, 2, tolerance=2)
    c = ed.controls[1]
    assert c.sigma == pytest.approx(20 * SIGMA_STEP**3)
    assert c.sigma_q == pytest.approx(10 * SIGMA_STEP**3)  # ratio kept
    assert ed.selected == 1
    ed.scroll(200, 155, -3, d0=True, tolerance=2)
    assert ed.controls[1].d0 == pytest.approx(4 - 3 * D0_STEP)
    ed.scroll(200, 155, -100, d0=True, tolerance=2)
    assert ed.controls[1].d0 == 0.0  # never negative
    assert ed.scroll(400, 400, 1, tolerance=2) is None
    assert ed.undo() and ed.controls[1].d0 == pytest.approx(4.0)
    assert ed.controls[1].sigma == pytest.approx(20 * SIGMA_STEP**3)
    assert ed.undo() and ed.controls == tuple(two())


def test_add_delete_update_undo_redo():
    ed = Editor()
    k = ed.add(30, 40)
    assert k == 0 and ed.selected == 0
    c = ed.controls[0]
    assert (c.x, c.y, c.theta) == (30, 40, 90)
    ed.update(0, sigma=12.0)
    ed.update(0, sigma=13.0)  # one slider drag
    ed.end_gesture()
    ed.update(0, angle=45.0)
    ed.add(60, 40)  # copies the selected vector's sigma and d0
    assert ed.controls[1].sigma == 13.0 and ed.selected == 1
    assert ed.delete() and len(ed.controls) == 1 and ed.selected is None
    assert not ed.delete()
    history = []
    while ed.undo():
        history.append(ed.controls)
    assert [len(h) for h in history] == [2, 1, 1, 1, 0]
    assert history[1][0].theta == 45 and history[2][0].sigma == 13 and history[3][0].sigma == 15
    while ed.redo():
        pass
    assert len(ed.controls) == 1 and ed.controls[0].theta == 45
    with pytest.raises(ValueError):
        ed.update(0, sigma=-1.0)
    assert ed.controls[0].sigma == 13.0


def test_new_edit_clears_redo_and_replace_all():
    ed = Editor(two())
    ed.delete(0)
    ed.undo()
    assert ed.can_redo
    ed.update(1, d0=1.0)
    assert not ed.can_redo
    before = ed.revision
    ed.replace_all(two()[:1])
    assert ed.revision > before and len(ed.controls) == 1
    assert ed.undo() and len(ed.controls) == 2
    ed.replace_all([], record=False)
    assert not ed.can_undo and not ed.can_redo and ed.controls == ()


def test_revision_counts_changes_only():
    ed = Editor(two())
    ed.update(0, sigma=10.0)  # same value: no change
    assert ed.revision == 0
    ed.press(100, 100, tolerance=2)
    ed.move(100, 100)
    assert ed.revision == 0
    ed.move(101, 100)
    assert ed.revision == 1
    assert math.isclose(ed.controls[0].x, 101)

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


def test_an_unzoomed_view_is_the_plain_fit():
    from elasticgl.apps.preview.editor import View

    canvas = (0.0, 0.0, 500.0, 300.0)
    plain = Letterbox.fit((400, 200), canvas)
    assert View().box((400, 200), canvas) == plain
    assert (plain.x, plain.y, plain.width, plain.height) == (0, 25, 500, 250)
    assert plain.visible(300) == plain.gl_viewport(300)


def test_zoom_keeps_the_point_under_the_cursor_and_is_clamped():
    from elasticgl.apps.preview.editor import MAX_ZOOM, MIN_ZOOM, View

    canvas, size = (0.0, 0.0, 500.0, 300.0), (400, 200)
    view = View()
    box = view.box(size, canvas)
    for factor, at in ((2.0, (100.0, 120.0)), (1.5, (400.0, 60.0)), (0.5, (250.0, 150.0))):
        under = box.to_image(*at)
        view.zoom_at(box, *at, factor)
        box = view.box(size, canvas)
        assert box.to_framebuffer(*under) == pytest.approx(at, abs=0.5)  # integer rectangle
    assert view.zoom == pytest.approx(1.5)
    assert box.width == round(1.5 * 500)
    view.zoom_at(box, 10.0, 10.0, 1e6)
    assert view.zoom == MAX_ZOOM
    view.zoom_at(view.box(size, canvas), 10.0, 10.0, 1e-6)
    assert view.zoom == MIN_ZOOM
    view.reset()
    assert view.box(size, canvas) == Letterbox.fit(size, canvas)


def test_pan_moves_the_image_with_the_cursor_and_keeps_it_in_view():
    from elasticgl.apps.preview.editor import View

    canvas, size = (0.0, 0.0, 500.0, 300.0), (400, 200)
    view = View(zoom=3.0)
    box = view.box(size, canvas)
    before = box.to_framebuffer(100.0, 80.0)
    view.pan(box, 30.0, -20.0)
    after = view.box(size, canvas).to_framebuffer(100.0, 80.0)
    assert (after[0] - before[0], after[1] - before[1]) == pytest.approx((30.0, -20.0), abs=0.5)
    view.pan(view.box(size, canvas), 1e6, -1e6)  # far away: the image's corner stays centred
    assert view.centre == (0.0, 200.0)
    box = view.box(size, canvas)
    assert box.visible(300) is not None


def test_a_zoomed_box_is_drawn_only_where_the_canvas_is():
    box = Letterbox.fit((100, 100), (0.0, 0.0, 200.0, 100.0), zoom=4.0, centre=(10.0, 90.0))
    assert (box.width, box.height) == (400, 400)
    assert (box.x, box.y) == (100 - 40, 50 - 360)
    # GL viewport of the visible part: x 60..200, y 0..90 of the canvas (top-left origin)
    assert box.visible(100) == (60, 10, 140, 90)
    far = Letterbox.fit((100, 100), (0.0, 0.0, 200.0, 100.0), zoom=4.0, centre=(-200.0, 0.0))
    assert far.visible(100) is None


def test_frame_fills_the_canvas_with_the_bounds_and_a_margin():
    from elasticgl.apps.preview.editor import FRAME_MARGIN, View

    canvas, size = (0.0, 0.0, 600.0, 400.0), (900, 1200)
    bounds = (300.0, 400.0, 500.0, 620.0)  # a small face in a tall photo
    view = View()
    view.frame(bounds, size, canvas)
    box = view.box(size, canvas)
    (x0, y0), (x1, y1) = box.to_framebuffer(*bounds[:2]), box.to_framebuffer(*bounds[2:])
    assert 0 < x0 < x1 < 600 and 0 < y0 < y1 < 400
    assert (y1 - y0) == pytest.approx(400 / (1 + 2 * FRAME_MARGIN), rel=0.01)  # height limits
    assert ((x0 + x1) / 2, (y0 + y1) / 2) == pytest.approx((300, 200), abs=1)
    assert view.zoom > 3

"""Glottal axis and edge displacements on synthetic glottis masks drawn with a known axis,
known edge positions and known orientation (docs/model.md §2)."""

import numpy as np
import pytest

from vfensemble.hsv import clip_axes, edge_displacements, fit_axis
from vfensemble.hsv.axis import anterior_side, contour_points, image_left_normal

FRACTIONS = (0.25, 0.5, 0.75)


def draw_glottis(shape, anterior_xy, angle_deg, length_px, half_width, right_width=None,
                 right_normal=None):
    """A mask whose pixel centres lie inside a glottis drawn around a known axis.

    The axis starts at `anterior_xy` and runs at `angle_deg` (image x axis, y down) for
    `length_px`; `half_width(f)` is the edge distance at fraction f of the length on the
    left side, `right_width(f)` on the side `right_normal` points to (default: the same).
    """
    right_width = right_width or half_width
    d = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    n = np.array([-d[1], d[0]]) if right_normal is None else np.asarray(right_normal)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    rel = np.stack([xx, yy], axis=-1) - np.asarray(anterior_xy, dtype=float)
    along, across = rel @ d, rel @ n
    f = along / length_px
    inside = (f >= 0) & (f <= 1)
    fc = np.clip(f, 0, 1)
    return inside & (across <= right_width(fc)) & (-across <= half_width(fc)), d, n


def wedge(f):
    """Half-width profile: narrow anterior end, widening towards the posterior end, px.

    Blunt (1.5 px) rather than pointed at the anterior end: where a glottis is narrower than a
    pixel no pixel centre falls inside it, so a pointed end would look shorter than drawn.
    """
    return np.interp(f, [0.0, 0.25, 0.5, 0.75, 1.0], [1.5, 3.1, 6.4, 8.2, 9.0])


@pytest.mark.parametrize("angle", [-90.0, -79.0, -45.0, 0.0, 13.0, 37.5, 61.0, 90.0, 123.0,
                                   180.0, 211.3])
def test_axis_angle_and_displacements_at_any_angle(angle):
    centre = np.array([100.0, 100.0])
    length = 110.0
    d = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    anterior = centre - 0.5 * length * d + np.array([0.37, -0.21])  # off the pixel grid
    mask, d, _ = draw_glottis((200, 200), anterior, angle, length, wedge)
    axis = fit_axis(contour_points(mask), anterior="auto", left_fold="image-right")
    diff = (axis.angle_deg - angle + 180.0) % 360.0 - 180.0
    assert abs(diff) < 0.5, (axis.angle_deg, angle)
    # the anterior end is the pointed end of the drawing (auto: the narrower end)
    assert np.linalg.norm(axis.anterior - anterior) < 1.5
    assert abs(axis.length_px - length) < 1.5
    left, right, is_open = edge_displacements(mask, axis, FRACTIONS)
    expected = wedge(np.asarray(FRACTIONS))
    assert is_open.all()
    # measured at the fitted axis' 25/50/75 % points; the profile's slope there moves the
    # true edge by < 0.05 px for the length error allowed above
    np.testing.assert_allclose(right, expected, atol=0.5)
    np.testing.assert_allclose(left, -expected, atol=0.5)


def test_anterior_and_left_fold_options_set_direction_and_sign():
    # a vertical glottis; the right fold's side is drawn twice as wide to tell the sides apart
    anterior = np.array([64.3, 20.4])
    narrow = lambda f: 0.5 * wedge(f)  # noqa: E731
    image_right = np.array([1.0, 0.0])
    mask, _, _ = draw_glottis((140, 128), anterior, 90.0, 100.0, narrow, wedge,
                              right_normal=image_right)
    points = contour_points(mask)

    top = fit_axis(points, anterior="top", left_fold="image-left")
    assert top.direction[1] > 0.99 and anterior_side(top) == "top"
    assert top.normal[0] > 0.99  # left fold image-left: the right fold is image-right
    left, right, _ = edge_displacements(mask, top, FRACTIONS)
    assert np.all(right > 0) and np.all(left < 0)
    # the right fold's edge lands on the drawn wide (image-right) boundary, the left on the
    # narrow one: position and sign, independent of where the fitted axis lies
    for f, lo, hi in zip(FRACTIONS, left, right, strict=True):
        p = top.point(f)
        f_true = (p[1] - anterior[1]) / 100.0
        assert abs(p[0] + hi * top.normal[0] - (anterior[0] + wedge(f_true))) < 0.5
        assert abs(p[0] + lo * top.normal[0] - (anterior[0] - narrow(f_true))) < 0.5

    flipped = fit_axis(points, anterior="top", left_fold="image-right")
    assert flipped.normal[0] < -0.99
    left2, right2, _ = edge_displacements(mask, flipped, FRACTIONS)
    np.testing.assert_allclose(right2, -left, atol=1e-4)  # the sides swap, signs follow
    np.testing.assert_allclose(left2, -right, atol=1e-4)

    bottom = fit_axis(points, anterior="bottom", left_fold="image-left")
    assert bottom.direction[1] < -0.99 and anterior_side(bottom) == "bottom"
    # the same image side is the right fold whichever end is anterior
    assert bottom.normal[0] > 0.99
    left3, _, _ = edge_displacements(mask, bottom, FRACTIONS)
    np.testing.assert_allclose(left3, left[::-1], atol=0.3)  # probes mirror along the axis


def test_image_left_normal_convention():
    assert np.allclose(image_left_normal(np.array([0.0, 1.0])), [-1, 0])
    assert np.allclose(image_left_normal(np.array([0.0, -1.0])), [-1, 0])
    # near-horizontal: the lower side (image-left after a quarter turn clockwise)
    assert np.allclose(image_left_normal(np.array([1.0, 0.0])), [0, 1])
    assert np.allclose(image_left_normal(np.array([-1.0, 0.0])), [0, 1])


def test_closed_sections_meet_at_the_contact_position():
    anterior = np.array([60.2, 15.3])
    # open only in the posterior half: the ventral probe (25 %) is closed
    profile = lambda f: np.where(f < 0.4, 0.0, wedge(f))  # noqa: E731
    mask, _, _ = draw_glottis((130, 120), anterior, 90.0, 100.0, profile)
    full, _, _ = draw_glottis((130, 120), anterior, 90.0, 100.0, wedge)
    axis = fit_axis(contour_points(full), anterior="top")
    left, right, is_open = edge_displacements(mask, axis, FRACTIONS)
    assert list(is_open) == [False, True, True]
    assert left[0] == right[0] == 0.0
    empty_left, empty_right, empty_open = edge_displacements(np.zeros_like(mask), axis)
    assert not empty_open.any() and not empty_left.any() and not empty_right.any()


def test_clip_axes_fixed_and_per_frame_hold_through_closed_frames():
    anterior = np.array([60.2, 15.3])
    scales = [1.0, 0.5, 0.0, 0.0, 0.7]  # frames 2 and 3 closed
    masks = np.stack([draw_glottis((130, 120), anterior, 85.0, 100.0,
                                   lambda f, s=s: s * wedge(f))[0] for s in scales])
    fixed = clip_axes(masks, "fixed", "top")
    assert all(a is fixed[0] for a in fixed)
    assert abs(fixed[0].angle_deg - 85.0) < 0.5
    per = clip_axes(masks, "per-frame", "top")
    assert per[2] is per[1] and per[3] is per[4]  # closed frames hold the nearest open one
    assert all(abs(a.angle_deg - 85.0) < 1.0 for a in per)
    assert clip_axes(np.zeros_like(masks)) is None

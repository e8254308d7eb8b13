"""The corner model fit of pincal.vision.subpixel: its Jacobian against finite differences, the
corner recovered from rendered corners of known truth (exact, noisy, occluded, at the border)."""

import cv2
import numpy as np
import pytest

from pincal.vision import subpixel as sp

SS = 8  # supersampling of the renders


def _corner_image(c, normals_deg, blur_px=1.2, dark=40.0, light=200.0, ramp=(0.6, -0.4),
                  size=(64, 64)):
    """A grey image (H, W) float of an X-junction at c [px]: two straight lines with normals at
    ``normals_deg``, the quadrants alternately dark and light, blurred by a Gaussian of
    ``blur_px``, plus a linear light ramp [grey levels / px]; each pixel the mean of SS x SS
    samples over its area (pixel (u, v) centred at (u, v))."""
    W, H = size
    s = (np.arange(W * SS) + 0.5) / SS - 0.5
    t = (np.arange(H * SS) + 0.5) / SS - 0.5
    x, y = np.meshgrid(s, t)
    n = [np.array([np.cos(np.radians(a)), np.sin(np.radians(a))]) for a in normals_deg]
    d1 = n[0][0] * (x - c[0]) + n[0][1] * (y - c[1])
    d2 = n[1][0] * (x - c[0]) + n[1][1] * (y - c[1])
    # each sample's share of the light side of each line, linear over the sample's width (a
    # sample-aligned step would put the edge on the 1/SS grid)
    e1 = np.clip(d1 * SS + 0.5, 0.0, 1.0) * 2 - 1
    e2 = np.clip(d2 * SS + 0.5, 0.0, 1.0) * 2 - 1
    pattern = (light + dark) / 2 + (light - dark) / 2 * e1 * e2
    fine = cv2.GaussianBlur(pattern, (0, 0), blur_px * SS)
    img = fine.reshape(H, SS, W, SS).mean(axis=(1, 3))
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    return img + ramp[0] * (u - c[0]) + ramp[1] * (v - c[1])


def _directions(normals_deg):
    """The lines' directions from their normals, 4° off (the start a grid of corners gives)."""
    return np.array([[np.cos(np.radians(a + 94.0)), np.sin(np.radians(a + 94.0))]
                     for a in normals_deg])


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    M, P = 3, 40
    X = rng.uniform(-6, 6, (M, P)) + 20.0
    Y = rng.uniform(-6, 6, (M, P)) + 30.0
    ramp = np.stack([X - 20.0, Y - 30.0], axis=-1)
    p = np.column_stack([20 + rng.normal(0, 0.3, M), 30 + rng.normal(0, 0.3, M),
                         rng.uniform(0, 1, M), rng.uniform(1.5, 2.5, M),
                         rng.uniform(1.0, 2.0, M), rng.uniform(1.0, 2.0, M),
                         rng.uniform(100, 140, M), rng.uniform(-80, 80, M),
                         rng.normal(0, 1, M), rng.normal(0, 1, M)])
    J = sp._jacobian(p, sp._terms(p, X, Y), ramp)
    h = 1e-6
    for k in range(10):
        dp = np.zeros_like(p)
        dp[:, k] = h
        fd = (sp._predict(p + dp, sp._terms(p + dp, X, Y), ramp)
              - sp._predict(p - dp, sp._terms(p - dp, X, Y), ramp)) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("normals_deg", [(0.0, 90.0), (12.0, 75.0), (-30.0, 38.0)])
def test_an_exact_corner_is_recovered(normals_deg):
    """Noise-free renders at sub-pixel positions, lines at 90°, 63° and 68° to each other, a
    light ramp across the window: the fit puts the corner within 0.003 px of the truth from a
    start 0.6 px off, with a profile (tanh) that is not the render's (a blurred step)."""
    rng = np.random.default_rng(1)
    for _ in range(4):
        c = np.array([31.0, 32.0]) + rng.uniform(-0.5, 0.5, 2)
        img = np.clip(np.round(_corner_image(c, normals_deg) * 16) / 16, 0, 255)
        start = c + np.array([0.5, -0.35])
        fit = sp.refine(img, start[None], _directions(normals_deg)[None], 12)
        assert fit.fitted[0] and fit.ok[0]
        assert np.linalg.norm(fit.pixels[0] - c) < 3e-3, (fit.pixels[0], c)


def test_noisy_corners_beat_cornersubpix():
    """With 6 grey levels of noise on a 160-level contrast (a camera's shot noise) and the
    render's light ramp (0.7 grey levels a pixel), the fit's corners scatter less than half as
    far as cornerSubPix's (on the 1-px smoothed copy the detector refines them on): RMS
    0.033 px against 0.28 px here (the ramp's gradient pulls cornerSubPix; the model has it)."""
    rng = np.random.default_rng(7)
    normals = (8.0, 80.0)
    clean = None
    e_fit, e_csp = [], []
    for _ in range(60):
        c = np.array([31.0, 32.0]) + rng.uniform(-0.5, 0.5, 2)
        clean = _corner_image(c, normals, blur_px=1.5)
        img = np.clip(np.round(clean + rng.normal(0, 6.0, clean.shape)), 0, 255).astype(np.uint8)
        start = c + rng.normal(0, 0.3, 2)
        fit = sp.refine(img, start[None], _directions(normals)[None], 12)
        assert fit.ok[0]
        e_fit.append(np.linalg.norm(fit.pixels[0] - c))
        smooth = cv2.GaussianBlur(img, (0, 0), 1.0)
        q = cv2.cornerSubPix(smooth, start.astype(np.float32).reshape(1, 1, 2), (12, 12),
                             (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50,
                                        1e-4)).reshape(2)
        e_csp.append(np.linalg.norm(q - c))
    rms_fit, rms_csp = np.sqrt(np.mean(np.square(e_fit))), np.sqrt(np.mean(np.square(e_csp)))
    assert rms_fit < 0.045, rms_fit
    assert rms_fit < 0.5 * rms_csp, (rms_fit, rms_csp)


def test_an_occluded_corner_is_told_by_what_the_fit_leaves():
    """A dark cable 3 px wide across the window, 4 px from the corner: the fit's RMS is more
    than three times a clear corner's (the detector leaves such corners out)."""
    rng = np.random.default_rng(5)
    normals = (10.0, 95.0)
    c = np.array([31.3, 31.8])
    clear = _corner_image(c, normals) + rng.normal(0, 3.0, (64, 64))
    cabled = clear.copy()
    u, v = np.meshgrid(np.arange(64), np.arange(64))
    cabled[np.abs((u - c[0]) * 0.6 + (v - c[1]) * 0.8 - 4.0) < 1.5] = 25.0
    fits = sp.refine(np.stack([clear, cabled]).reshape(128, 64),
                     np.array([c, c + [0, 64]]), np.repeat(_directions(normals)[None], 2, 0), 12)
    assert fits.fitted.all()
    assert not fits.ok[1] or fits.rms[1] > 3.0 * fits.rms[0], fits.rms


def test_a_window_across_the_image_border_is_not_fitted():
    normals = (0.0, 90.0)
    c = np.array([5.2, 31.6])
    img = _corner_image(c, normals)
    fit = sp.refine(img, c[None] + 0.3, _directions(normals)[None], 12)
    assert not fit.fitted[0] and not fit.ok[0]
    np.testing.assert_array_equal(fit.pixels[0], c + 0.3)


def test_line_directions_of_a_grid():
    """Row and column directions of a sheared grid, at the edges and inside."""
    j, i = np.meshgrid(np.arange(4), np.arange(3), indexing="xy")
    grid = np.stack([10 * j + 3 * i, 8 * i], axis=-1).astype(float)  # (rows 3, cols 4, 2)
    d = sp.line_directions(grid)
    np.testing.assert_allclose(d[..., 0, :], np.broadcast_to([1.0, 0.0], (3, 4, 2)))
    np.testing.assert_allclose(d[..., 1, :], np.broadcast_to(np.array([3.0, 8.0])
                                                             / np.hypot(3, 8), (3, 4, 2)))


def test_line_directions_of_a_partial_or_degenerate_grid():
    """A missing neighbour: the one-sided difference; both missing, or neighbours on top of each
    other: NaN (that corner is not fitted), without a warning."""
    import warnings

    grid = np.array([[[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]],
                     [[0.0, 8.0], [np.nan, np.nan], [20.0, 8.0]]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = sp.line_directions(grid)
        flat = sp.line_directions(np.zeros((2, 2, 2)))
    np.testing.assert_allclose(d[0, 1, 0], [1.0, 0.0])          # row line, central
    np.testing.assert_allclose(d[0, 1, 1], [np.nan, np.nan])    # column neighbour missing
    np.testing.assert_allclose(d[1, 0, 0], [np.nan, np.nan])    # both row neighbours missing
    np.testing.assert_allclose(d[1, 2, 1], [0.0, 1.0])          # column line, one-sided
    assert np.isnan(flat).all()


def test_the_predicted_std_is_the_scatter():
    """The fit's predicted std of a corner (σ² (JᵀJ)⁻¹ at the residuals' variance) against the
    scatter of 60 noisy renders of it: within 25% (white noise, the model near the render)."""
    rng = np.random.default_rng(11)
    normals = (8.0, 80.0)
    c = np.array([31.3, 32.2])
    clean = _corner_image(c, normals, blur_px=1.5)
    err, std = [], []
    for _ in range(60):
        img = clean + rng.normal(0, 6.0, clean.shape)
        fit = sp.refine(img, (c + rng.normal(0, 0.2, 2))[None], _directions(normals)[None], 12)
        assert fit.ok[0]
        err.append(np.linalg.norm(fit.pixels[0] - c))
        std.append(fit.std[0])
    rms, predicted = np.sqrt(np.mean(np.square(err))), np.sqrt(np.mean(np.square(std)))
    assert 0.8 < rms / predicted < 1.25, (rms, predicted)


def test_strips_along_the_lines_are_point_symmetric_and_miss_the_markers():
    """A ChArUco corner's pixels: those within the white margin (less the blur's) of either
    line, none inside a marker, the same weight at c + o and c - o (no lean to either side)."""
    steps = np.array([[[20.0, 3.0], [-2.0, 18.0]]])  # one square along the row, the column line
    inv = np.linalg.inv(steps[0].T)[None]
    c = np.array([[100.3, 80.6]])
    o = np.arange(-12, 13, dtype=float)
    ox, oy = [a.ravel() for a in np.meshgrid(o, o)]
    X, Y = (np.round(c[0, 0]) + ox)[None], (np.round(c[0, 1]) + oy)[None]
    w = sp._strips(X, Y, c, inv, 0.2)[0]
    mirrored = sp._strips(2 * c[0, 0] - X, 2 * c[0, 1] - Y, c, inv, 0.2)[0]
    assert np.allclose(w, mirrored)
    ab = np.stack([X[0] - c[0, 0], Y[0] - c[0, 1]], axis=1) @ inv[0].T  # (a, b) in squares
    marker = np.all(np.abs(np.abs(ab) - 0.5) < 0.3, axis=1)  # a marker's 0.6 squares
    assert marker.sum() > 20 and np.all(w[marker] == 0)
    on_row_line = (np.abs(ab[:, 1]) < 0.02) & (np.abs(ab[:, 0]) < 0.5)
    assert on_row_line.any() and np.all(w[on_row_line] == 1)

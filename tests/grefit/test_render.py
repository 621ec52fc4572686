"""Renderer: pixels, depth and ids against an independent ray caster and cv2.projectPoints."""

import cv2
import numpy as np
import pytest

import grefit.render as render_mod
from grefit.hand import HandModel, segment_index
from grefit.mesh import segment_meshes
from grefit.render import Renderer, RenderError, RenderStyle, gl_context
from grefit.rig import PalmPose, StereoRig, default_palm_pose, default_rig

HAND = HandModel()
INDEX_DISTAL_ID = segment_index("index", 2) + 1


@pytest.fixture(scope="module")
def renderer():
    return Renderer()


def posed_triangles(angles, cam_from_hand):
    """(T, 3, 3) triangles in the camera frame and (T,) rendered segment ids."""
    frames = cam_from_hand @ HAND.forward(angles)[0]
    tris, ids = [], []
    for k, m in enumerate(segment_meshes(HAND)):
        v = m.vertices @ frames[k, :3, :3].T + frames[k, :3, 3]
        tris.append(v[m.faces])
        ids.append(np.full(len(m.faces), k + 1))
    return np.concatenate(tris), np.concatenate(ids)


def ray_cast(dirs, tris, tri_ids, chunk=64):
    """Möller–Trumbore from the camera centre: (R, 3) directions -> hit Z (inf: none) and id (0: none)."""
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    z_out, id_out = np.full(len(dirs), np.inf), np.zeros(len(dirs), int)
    for s in range(0, len(dirs), chunk):
        d = dirs[s:s + chunk, None, :]
        p = np.cross(d, e2)
        det = np.einsum("rtk,tk->rt", p, e1)
        inv = 1.0 / np.where(np.abs(det) < 1e-15, np.nan, det)
        tvec = -v0
        u = np.einsum("rtk,tk->rt", p, tvec) * inv
        q = np.cross(tvec, e1)
        v = np.einsum("rk,tk->rt", d[:, 0], q) * inv
        t = np.einsum("tk,tk->t", e2, q) * inv
        hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        t = np.where(hit, t, np.inf)
        best = np.argmin(t, axis=1)
        tb = t[np.arange(len(best)), best]
        z_out[s:s + chunk] = tb * dirs[s:s + chunk, 2]
        id_out[s:s + chunk] = np.where(np.isfinite(tb), tri_ids[best], 0)
    return z_out, id_out


def sample_pixels(ids, rng, n_fg=300, n_bg=60):
    fg = np.argwhere(ids > 0)
    bg = np.argwhere(ids == 0)
    pick = np.vstack([fg[rng.choice(len(fg), n_fg, replace=False)], bg[rng.choice(len(bg), n_bg, replace=False)]])
    return pick[:, 1], pick[:, 0]  # u, v


@pytest.mark.parametrize("distorted", [False, True])
def test_depth_and_ids_match_ray_casting(renderer, distorted):
    rig = default_rig()
    if distorted:
        rig = StereoRig(rig.K1, [-0.12, 0.08, 0.001, -0.001, 0.0], rig.K2, rig.D2, rig.R, rig.T, rig.image_size)
    palm = default_palm_pose()
    a = np.array([20, 10, 20, 20, 5, 30, 40, 27, 0, 10, 60, 40, -5, 40, 20, 13, -10, 60, 80, 53], float)
    out = renderer.render(a, rig, "left", palm)
    u, v = sample_pixels(out.ids, np.random.default_rng(0))
    pts = np.stack([u, v], -1).astype(np.float64).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pts, rig.K1, rig.D1).reshape(-1, 2)  # the pixel centre's viewing ray
    dirs = np.c_[xy, np.ones(len(xy))]
    z, ids = ray_cast(dirs, *posed_triangles(a, palm.matrix))
    agree = ids == out.ids[v, u]
    assert agree.mean() >= 0.98
    fg = agree & (ids > 0)
    err = np.abs(out.depth[v, u][fg] - z[fg])
    if distorted:  # resampled: bilinear inside surfaces, nearest at their edges
        assert np.median(err) < 1e-5 and np.percentile(err, 95) < 3e-4
    else:
        assert err.max() < 2e-5
    assert np.all(np.isinf(out.depth[v, u][agree & (ids == 0)]))


def tip_apex(ids, seg_id):
    """Sub-pixel apex of an upward-pointing fingertip: a circle fitted to the cap's mask edges."""
    rows = np.flatnonzero((ids == seg_id).any(axis=1))
    top = rows[0]
    widths = [(ids[r] == seg_id).sum() for r in rows[:40]]
    rho = max(widths) / 2.0
    pts = []
    for r in range(top, top + int(0.7 * rho)):
        cols = np.flatnonzero(ids[r] == seg_id)
        pts += [(cols[0] - 0.5, r), (cols[-1] + 0.5, r)]
    pts = np.array(pts, float)
    A = np.c_[2 * pts, np.ones(len(pts))]
    (uc, vc, c), *_ = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)
    radius = np.sqrt(c + uc**2 + vc**2)
    return np.array([uc, vc - radius])


def pose_tip_at(target_cam, angles):
    """Palm facing the camera (fingers up) with the index fingertip at ``target_cam``."""
    R = np.diag([1.0, -1.0, -1.0])
    return PalmPose(R, np.asarray(target_cam) - R @ HAND.fingertips(angles)[1])


def test_rendered_fingertip_within_half_a_pixel(renderer):
    rig = default_rig()
    a = np.zeros(20)
    a[4] = -4.0  # cancel the index finger's rest splay: it points straight up
    palm = pose_tip_at([0.03, 0.0, 0.35], a)  # between the cameras: 69 px off-centre in each view
    tip = palm.apply(HAND.fingertips(a)[1])
    errs = []
    for view in ("left", "right"):
        out = renderer.render(a, rig, view, palm)
        px = rig.project(tip[None], view)[0]
        errs.append(np.linalg.norm(tip_apex(out.ids, INDEX_DISTAL_ID) - px))
    assert max(errs) < 0.5, errs


def test_fingertip_pointing_at_the_camera_is_at_its_pixel(renderer):
    rig = default_rig()
    a = np.zeros(20)
    a[5] = 90.0  # index MCP flexed: the finger points at the camera
    palm = default_palm_pose()
    tip = palm.apply(HAND.fingertips(a)[1])
    out = renderer.render(a, rig, "left", palm)
    u, v = np.rint(rig.project(tip[None], "left")[0]).astype(int)
    assert out.ids[v, u] == INDEX_DISTAL_ID
    assert out.depth[v, u] == pytest.approx(tip[2], abs=1e-4)
    assert np.nanmin(np.where(out.ids == INDEX_DISTAL_ID, out.depth, np.nan)) == pytest.approx(tip[2], abs=1e-4)


def test_disparity_of_rendered_depth_is_fB_over_Z(renderer):
    rig = default_rig()  # rectified: R = I, same K
    f, B = rig.K1[0, 0], rig.baseline
    palm = default_palm_pose()
    a = np.zeros(20)
    left = renderer.render(a, rig, "left", palm)
    right = renderer.render(a, rig, "right", palm)
    v, u = np.nonzero(left.ids > 0)
    z = left.depth[v, u]
    disparity = f * B / z
    # the same surface point, reprojected by cv2.projectPoints from the left pixel's ray
    X = np.c_[(u - rig.K1[0, 2]) / f * z, (v - rig.K1[1, 2]) / f * z, z]
    np.testing.assert_allclose(rig.project(X, "right")[:, 0], u - disparity, atol=1e-6)
    ur = np.rint(u - disparity).astype(int)
    inside = (ur >= 0) & (ur < rig.width)
    same = right.ids[v[inside], ur[inside]] == left.ids[v[inside], u[inside]]
    dz = np.abs(right.depth[v[inside], ur[inside]] - z[inside])[same]
    assert same.mean() > 0.97
    assert np.median(dz) < 1e-4 and np.mean(dz < 1.5e-3) > 0.97
    # fingertip apexes: left minus right column equals f B / Z of the tip
    b = np.zeros(20)
    b[4] = -4.0
    palm2 = pose_tip_at([0.03, 0.0, 0.33], b)
    tip = palm2.apply(HAND.fingertips(b)[1])
    ul = tip_apex(renderer.render(b, rig, "left", palm2).ids, INDEX_DISTAL_ID)[0]
    ur_ = tip_apex(renderer.render(b, rig, "right", palm2).ids, INDEX_DISTAL_ID)[0]
    assert ul - ur_ == pytest.approx(f * B / tip[2], abs=0.5)


def test_outputs_types_and_style_effects(renderer):
    rig, palm, a = default_rig(), default_palm_pose(), np.zeros(20)
    plain = renderer.render(a, rig, "left", palm)
    assert plain.rgb.shape == (480, 640, 3) and plain.rgb.dtype == np.uint8
    assert plain.depth.dtype == np.float32 and plain.ids.dtype == np.uint8
    assert set(np.unique(plain.ids)) == set(range(17))  # background, palm and all 15 phalanges
    bg = plain.rgb[plain.ids == 0]
    assert np.all(bg == bg[0])
    for kind in ("noise", "clutter"):
        o = renderer.render(a, rig, "left", palm, RenderStyle(background=kind, seed=3))
        assert o.rgb[o.ids == 0].std() > 5
        np.testing.assert_array_equal(o.ids, plain.ids)
        np.testing.assert_array_equal(o.rgb[o.ids > 0], plain.rgb[plain.ids > 0])
    noisy = renderer.render(a, rig, "left", palm, RenderStyle(noise_sigma=4.0))
    assert 2.0 < (noisy.rgb.astype(float) - plain.rgb).std() < 6.0
    blurred = renderer.render(a, rig, "left", palm, RenderStyle(blur_sigma=1.5))
    lap = lambda img: cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var()
    assert lap(blurred.rgb) < 0.5 * lap(plain.rgb)
    dark = renderer.render(a, rig, "left", palm, RenderStyle(skin_rgb=(0.4, 0.3, 0.2)))
    assert dark.rgb[dark.ids > 0].mean() < plain.rgb[plain.ids > 0].mean() - 30


def test_one_context_per_process(renderer):
    assert Renderer(320, 240).ctx is renderer.ctx is gl_context()


def test_missing_egl_names_the_debian_packages(monkeypatch):
    import moderngl

    def broken(**kw):
        raise OSError("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(render_mod, "_CONTEXT", None)
    monkeypatch.setattr(moderngl, "create_standalone_context", broken)
    with pytest.raises(RenderError) as e:
        gl_context()
    msg = str(e.value)
    assert "\n" not in msg
    for pkg in ("libegl1", "libgl1", "libegl-mesa0", "libgl1-mesa-dri"):
        assert pkg in msg


@pytest.mark.parametrize("distorted", [False, True])
def test_a_window_is_that_part_of_the_whole_image(renderer, distorted):
    rig, palm = default_rig(), default_palm_pose()
    if distorted:
        rig = StereoRig(rig.K("left"), np.array([-0.2, 0.05, 0, 0, 0]), rig.K("right"), np.zeros(5),
                        rig.R, rig.T, rig.image_size)
    a = np.zeros(20)
    a[[5, 6, 7]] = (40.0, 50.0, 30.0)
    style = RenderStyle(background="clutter", seed=5)
    full = renderer.render(a, rig, "left", palm, style)
    ys, xs = np.nonzero(full.ids)
    win = (int(xs.min()) - 13, int(ys.min()) + 40, 151, 97)  # cuts through the hand
    part = renderer.render(a, rig, "left", palm, style, window=win)
    x0, y0 = win[:2]
    sl = np.s_[y0:y0 + 97, x0:x0 + 151]
    assert part.rgb.shape == (97, 151, 3) and part.depth.shape == part.ids.shape == (97, 151)
    assert np.mean(part.ids != full.ids[sl]) < 1e-3  # rasterisation ties at a few edge pixels at most
    same = (part.ids == full.ids[sl])
    assert np.percentile(np.abs(part.rgb.astype(int) - full.rgb[sl])[same], 99.9) <= 1
    fg = same & (part.ids > 0)
    np.testing.assert_allclose(part.depth[fg], full.depth[sl][fg], rtol=1e-5)
    # clipped to the image, and depth only when asked for
    edge = renderer.render(a, rig, "left", palm, window=(600, 450, 100, 100), depth=False)
    assert edge.rgb.shape == (30, 40, 3) and edge.depth is None


def test_a_window_outside_the_image_is_refused(renderer):
    rig, palm = default_rig(), default_palm_pose()
    for bad in [(700, 0, 10, 10), (0, 0, 0, 5), "big"]:
        with pytest.raises(ValueError, match="window"):
            renderer.render(np.zeros(20), rig, "left", palm, window=bad)


@pytest.mark.parametrize("length", [150.0, 230.0])
def test_rendered_fingertip_within_half_a_pixel_for_other_hand_sizes(length):
    hand = HandModel(length)
    renderer = Renderer(hand=hand)
    rig = default_rig()
    a = np.zeros(20)
    a[4] = -4.0  # the index finger points straight up
    R = np.diag([1.0, -1.0, -1.0])
    palm = PalmPose(R, np.array([0.03, 0.0, 0.35]) - R @ hand.fingertips(a)[1])
    tip = palm.apply(hand.fingertips(a)[1])
    for view in ("left", "right"):
        out = renderer.render(a, rig, view, palm)
        assert np.linalg.norm(tip_apex(out.ids, INDEX_DISTAL_ID) - rig.project(tip[None], view)[0]) < 0.5
    b = np.zeros(20)
    b[5] = 90.0  # pointing at the camera: the tip's pixel shows the tip at its depth
    palm = default_palm_pose()
    tip = palm.apply(hand.fingertips(b)[1])
    out = renderer.render(b, rig, "left", palm)
    u, v = np.rint(rig.project(tip[None], "left")[0]).astype(int)
    assert out.ids[v, u] == INDEX_DISTAL_ID and out.depth[v, u] == pytest.approx(tip[2], abs=1e-4)

"""grefit.stereo: local disparity on synthetic stereo pairs of known disparity."""

import cv2
import numpy as np
import pytest

from grefit.rig import PalmPose, StereoRig
from grefit.stereo import TipStereo, depth_range_for, to_camera, to_hand

K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
W, H = 640, 480


def plain_rig():
    return StereoRig(K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.06, 0, 0], (W, H))


def blob_texture(seed, n=6000, colour=None):
    """Random Gaussian blobs: a texture evaluated exactly at any sub-pixel shift."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1, 1, (n, 3)) if colour is None else np.asarray(colour) * rng.uniform(0.3, 1, (n, 1))
    return dict(x=rng.uniform(-300, W + 300, n), y=rng.uniform(-20, H + 20, n), s=rng.uniform(1.5, 4, n), c=c)


def draw(tex, shift=0.0, mask=None, base=128.0):
    """Render the blobs shifted left by ``shift`` pixels (the right view of a disparity ``shift``)."""
    img = np.full((H, W, 3), base, np.float32)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    for x, y, s, c in zip(tex["x"], tex["y"], tex["s"], tex["c"]):
        x = x - shift
        x0, x1 = int(max(0, x - 4 * s)), int(min(W, x + 4 * s + 1))
        y0, y1 = int(max(0, y - 4 * s)), int(min(H, y + 4 * s + 1))
        if x1 <= x0 or y1 <= y0:
            continue
        g = np.exp(-((xx[y0:y1, x0:x1] - x) ** 2 + (yy[y0:y1, x0:x1] - y) ** 2) / (2 * s * s))
        img[y0:y1, x0:x1] += g[..., None] * c * 110
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def texture_pair():
    tex = blob_texture(1)
    d = 101.37
    return draw(tex), draw(tex, d), d


def test_constant_disparity_sub_pixel(texture_pair):
    left, right, d = texture_pair
    st = TipStereo(plain_rig(), depth_range=(0.3, 0.8))
    rng = np.random.default_rng(0)
    tips = np.c_[rng.uniform(160, 620, 10), rng.uniform(20, 460, 10)]
    m = st.measure(left, right, tips)
    ok = m.ok[0]
    assert ok.sum() >= 8  # a template on a nearly flat patch of the texture may be refused
    assert np.abs(m.disparity[0] - d).max() < 0.05
    # triangulation: depth f B / d on the left line of sight
    z = 800.0 * 0.06 / d
    P = m.points_cam[0][ok]
    assert np.allclose(P[:, 2], z, rtol=1e-3)
    assert np.allclose(P[:, 0], (tips[ok, 0] - K[0, 2]) * P[:, 2] / K[0, 0], atol=1e-6)
    assert np.isnan(m.points_cam[0][~ok]).all()
    assert np.all(m.lr_error[0] < 0.5) and np.all(m.confidence[0][m.ok[0]] > 0.5)


def test_batch_matches_single(texture_pair):
    left, right, _ = texture_pair
    st = TipStereo(plain_rig(), depth_range=(0.3, 0.8))
    tips = np.array([[300.0, 200.0], [400.5, 250.2], [500.0, 100.0], [250.0, 300.0], [350.0, 420.0]])
    one = st.measure(left, right, tips)
    many = st.measure(np.stack([left, left]), np.stack([right, right]), np.stack([tips, tips[::-1]]))
    assert np.allclose(many.disparity[0], one.disparity[0])
    assert np.allclose(many.disparity[1], one.disparity[0][::-1])


def test_refinement_beats_parabola(texture_pair):
    left, right, d = texture_pair
    rng = np.random.default_rng(1)
    tips = np.c_[rng.uniform(160, 620, 20), rng.uniform(20, 460, 20)]
    lk = TipStereo(plain_rig(), depth_range=(0.3, 0.8)).measure(left, right, tips)
    para = TipStereo(plain_rig(), depth_range=(0.3, 0.8), lk_iter=0).measure(left, right, tips)
    assert np.abs(lk.disparity - d).mean() < 0.5 * np.abs(para.disparity - d).mean()


def test_foreground_at_occlusion_edge():
    """A tip on the boundary of a nearer disc of another colour takes the disc's disparity."""
    d_back, d_front = 70.0, 110.0
    back = blob_texture(2, colour=(0.2, 0.6, 1.0))
    front = blob_texture(3, colour=(1.0, 0.7, 0.5))
    cx, cy, r = 420.0, 240.0, 45.0
    yy, xx = np.mgrid[0:H, 0:W]

    def view(shift_b, shift_f):
        img_b = draw(back, shift_b, base=60)
        img_f = draw(front, shift_f, base=200)
        inside = (xx - (cx - shift_f)) ** 2 + (yy - cy) ** 2 <= r * r
        return np.where(inside[..., None], img_f, img_b)

    left, right = view(0.0, 0.0), view(d_back, d_front)
    ang = np.radians([0, 60, 120, 180, 240, 300])
    tips = np.c_[cx + (r - 1.5) * np.cos(ang), cy + (r - 1.5) * np.sin(ang)]
    m = TipStereo(plain_rig(), depth_range=(0.3, 0.8)).measure(left, right, tips, inward_px=(cx, cy))
    assert m.ok[0].sum() >= 5
    assert np.all(np.abs(m.disparity[0][m.ok[0]] - d_front) < 1.0)


def test_textureless_and_unrelated_are_rejected(texture_pair):
    left, _, _ = texture_pair
    st = TipStereo(plain_rig(), depth_range=(0.3, 0.8))
    flat = np.full_like(left, 90)
    tips = np.array([[300.0, 200.0], [400.0, 250.0], [500.0, 100.0]])
    assert not st.measure(flat, flat, tips).ok.any()
    # an unrelated right image: the score, uniqueness and left-right checks refuse most
    # (small templates do match random texture by chance; the PSOMs' residual catches more)
    other = draw(blob_texture(9))
    rng = np.random.default_rng(0)
    many = np.c_[rng.uniform(160, 620, 60), rng.uniform(20, 460, 60)]
    assert st.measure(left, other, many).ok.mean() < 0.5
    assert st.measure(left, draw(blob_texture(1), 101.37), many).ok.mean() > 0.8


def test_rectified_rig_with_rotation_and_distortion():
    """A textured plane seen by a verged, distorted rig: triangulated points lie on the plane."""
    ang = np.radians(3.0)
    R = cv2.Rodrigues(np.array([0.0, ang, 0.01]))[0]
    T = np.array([-0.06, 0.002, 0.001])
    D1 = np.array([-0.05, 0.01, 0, 0, 0])
    D2 = np.array([-0.04, 0.008, 0, 0, 0])
    K2 = K.copy()
    K2[0, 0] = K2[1, 1] = 810.0
    rig = StereoRig(K, D1, K2, D2, R, T, (W, H))
    Z = 0.45
    rng = np.random.default_rng(4)
    n = 20000
    bx, by = rng.uniform(-0.3, 0.3, n), rng.uniform(-0.22, 0.22, n)
    bs, bc = rng.uniform(0.0015, 0.004, n), rng.uniform(-1, 1, (n, 3))

    def view(Kv, Dv, Rv, tv):
        uv = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 1, 2).astype(np.float64)
        ray = cv2.undistortPoints(uv, Kv, Dv).reshape(-1, 2)
        d = np.c_[ray, np.ones(len(ray))] @ Rv  # view ray in the left camera frame
        c = -Rv.T @ tv
        s = (Z - c[2]) / d[:, 2]
        P = c + s[:, None] * d
        img = np.full((H * W, 3), 128.0)
        from scipy.spatial import cKDTree

        tree = cKDTree(np.c_[bx, by])
        for k in range(4):
            dist, j = tree.query(P[:, :2], k=[k + 1])
            j = j[:, 0]
            g = np.exp(-((P[:, 0] - bx[j]) ** 2 + (P[:, 1] - by[j]) ** 2) / (2 * bs[j] ** 2))
            img += g[:, None] * bc[j] * 110
        return np.clip(img, 0, 255).reshape(H, W, 3).astype(np.uint8)

    left = view(K, D1, np.eye(3), np.zeros(3))
    right = view(K2, D2, R, T)
    st = TipStereo(rig, depth_range=(0.3, 0.7))
    assert not st.identity
    tips = np.c_[rng.uniform(150, 560, 12), rng.uniform(60, 420, 12)]
    m = st.measure(left, right, tips)
    assert m.ok.sum() >= 9
    z = m.points_cam[0][m.ok[0], 2]
    assert np.abs(z - Z).max() < 0.002
    # the line of sight of each measured point passes through its left pixel
    uv = rig.project(m.points_cam[0][m.ok[0]], "left")
    assert np.abs(uv - tips[m.ok[0]]).max() < 0.05


def test_hand_frame_round_trip_and_depth_range():
    R = cv2.Rodrigues(np.array([0.3, -0.2, 0.1]))[0]
    pose = PalmPose(R, [0.01, 0.09, 0.37])
    pts = np.random.default_rng(0).normal(size=(7, 3)) * 0.05
    assert np.allclose(to_hand(to_camera(pts, pose), pose), pts)
    near, far = depth_range_for(pose)
    assert near < 0.37 < far


def test_bad_inputs():
    st = TipStereo(plain_rig())
    img = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(ValueError):
        st.measure(img, img[:, :320], np.zeros((5, 2)))
    with pytest.raises(ValueError):
        st.measure(img[:240], img[:240], np.zeros((5, 2)))
    with pytest.raises(ValueError):
        TipStereo(plain_rig(), depth_range=(1.0, 0.5))
    # tips outside the image or NaN are simply not measured
    m = st.measure(img, img, np.array([[np.nan, 3.0], [-50.0, 10.0], [700.0, 20.0]]))
    assert not m.ok.any() and np.isnan(m.points_cam).all()


def test_disparity_range_picks_among_repeated_patterns():
    # a texture repeating every 30 px along the rows: matches at d, d +- 30, ... look alike
    period, d = 30, 80.4
    base = blob_texture(5, n=160)
    base["x"] = base["x"] % period
    tex = {k: np.concatenate([v] * 26) for k, v in base.items()}
    tex["x"] = tex["x"] + np.repeat(np.arange(26) * period - 30.0, len(base["x"]))
    left, right = draw(tex), draw(tex, d)
    st = TipStereo(plain_rig(), depth_range=(0.3, 0.8), fallback_half=None)
    tips = np.array([[300.0, 200.0], [420.0, 260.0], [520.0, 150.0]])
    free = st.measure(left, right, tips)
    assert not free.ok.any()  # equal peaks 30 px apart: ambiguous, refused
    near = st.measure(left, right, tips, disparity_range=np.tile([d - 6, d + 6], (3, 1)))
    assert near.ok.all() and np.abs(near.disparity[0] - d).max() < 0.1
    far = st.measure(left, right, tips, disparity_range=np.tile([d + 24, d + 36], (3, 1)))
    assert far.ok.all() and np.abs(far.disparity[0] - (d + period)).max() < 0.1
    # no peak inside the range: nothing is made up at its edge
    between = st.measure(left, right, tips, disparity_range=np.tile([d + 10, d + 18], (3, 1)))
    assert not between.ok.any()
    # NaN rows: no limit for that tip
    mixed = st.measure(left, right, tips, disparity_range=np.array([[d - 6, d + 6], [np.nan, np.nan], [d - 6, d + 6]]))
    assert mixed.ok[0].tolist() == [True, False, True]
    with pytest.raises(ValueError, match="disparity_range"):
        st.measure(left, right, tips, disparity_range=np.zeros((2, 2)))


def verged_rig():
    R = cv2.Rodrigues(np.array([0.0, np.radians(3.0), 0.01]))[0]
    K2 = K.copy()
    K2[0, 0] = K2[1, 1] = 810.0
    return StereoRig(K, np.array([-0.05, 0.01, 0, 0, 0]), K2, np.array([-0.04, 0.008, 0, 0, 0]), R,
                     np.array([-0.06, 0.002, 0.001]), (W, H))


@pytest.mark.parametrize("make_rig", [plain_rig, verged_rig])
def test_triangulate_pairs_recovers_points_seen_in_both_views(make_rig):
    rig = make_rig()
    rng = np.random.default_rng(2)
    pts = np.concatenate([rng.uniform(-0.08, 0.08, (3, 5, 2)), rng.uniform(0.3, 0.5, (3, 5, 1))], axis=2)
    # the two pixels of each point by OpenCV's own projection with distortion
    rvec, _ = cv2.Rodrigues(rig.R)
    pl = cv2.projectPoints(pts.reshape(-1, 3), np.zeros(3), np.zeros(3), rig.K1, rig.D1)[0].reshape(3, 5, 2)
    pr = cv2.projectPoints(pts.reshape(-1, 3), rvec, np.asarray(rig.T, float), rig.K2, rig.D2)[0].reshape(3, 5, 2)
    st = TipStereo(rig, depth_range=(0.2, 0.7))
    m = st.triangulate_pairs(pl, pr)
    assert m.ok.all() and m.lr_error.max() < 1e-3
    np.testing.assert_allclose(m.points_cam, pts, atol=1e-6)
    # one pair: (n, 2) in, batch axis of 1 out
    one = st.triangulate_pairs(pl[0], pr[0])
    np.testing.assert_allclose(one.points_cam[0], pts[0], atol=1e-6)


def test_triangulate_pairs_checks_the_row_and_the_depth_range():
    st = TipStereo(plain_rig(), depth_range=(0.3, 0.5))
    left = np.array([[300.0, 200.0], [300.0, 200.0], [300.0, 200.0], [300.0, 200.0], [np.nan, 1.0]])
    # disparities 120 px (z = 0.4 m), the same 2.5 px off the row, 200 px (0.24 m: too near), 40 px (1.2 m: too far)
    right = np.array([[180.0, 201.0], [180.0, 202.5], [100.0, 200.0], [260.0, 200.0], [100.0, 1.0]])
    m = st.triangulate_pairs(left, right)
    assert m.ok[0].tolist() == [True, False, False, False, False]
    assert m.points_cam[0, 0, 2] == pytest.approx(800.0 * 0.06 / 120.0)
    assert np.isnan(m.points_cam[0, 1:]).all()
    assert st.triangulate_pairs(left, right, epipolar_px=3.0).ok[0].tolist() == [True, True, False, False, False]
    assert not st.triangulate_pairs(left, right, valid=[False] * 5).ok.any()
    with pytest.raises(ValueError, match="right_px"):
        st.triangulate_pairs(left, right[:4])
    with pytest.raises(ValueError, match="epipolar_px"):
        st.triangulate_pairs(left, right, epipolar_px=0)


def test_flat_windows_score_zero_not_round_off():
    # sparse blobs on a flat grey: along a wide search (a near, wide-baseline rig) most right windows are
    # flat; their float32 variance and numerator are round-off, and the ratio scored up to ~1000, beating
    # the true match (then refused by the left-right check, or taken)
    tex = blob_texture(1, n=2500)
    d = 120.0
    left, right = draw(tex), draw(tex, d)
    rig = StereoRig(K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.03, 0, 0], (W, H))
    st = TipStereo(rig, depth_range=(0.12, 0.32))
    assert st.d_hi - st.d_lo > 100  # a long band
    rng = np.random.default_rng(0)
    tips = np.c_[rng.uniform(d + 10, W - 10, 40), rng.uniform(10, H - 10, 40)]
    m = st.measure(left, right, tips)
    assert np.nanmax(m.score) <= 1.0 + 1e-6  # a correlation coefficient
    flat = np.zeros((1, st.n, st.band_width, 3), np.uint8) + 128
    tmpl = left[None, :st.n, :st.n].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    w = np.full((1, st.n, st.n), 1.0 / st.n ** 2, np.float32)
    scores, _ = st._ncc(flat[..., 0].astype(np.float32), tmpl, w)
    assert np.all(scores == 0.0)
    ok = m.ok[0]
    assert ok.sum() >= 21  # 18 before: true matches lost to round-off peaks (the rest: flat templates, refused)
    np.testing.assert_allclose(m.disparity[0][ok], d, atol=0.05)


def test_each_tip_measures_the_same_alone_or_in_a_batch(texture_pair):
    # the Lucas-Kanade refinement stopped when the slowest tip of the whole batch converged, so a tip's
    # disparity (and grefit process --stereo template/fused angles) depended on the tips measured beside it
    left, right, _ = texture_pair
    st = TipStereo(plain_rig(), depth_range=(0.3, 0.8))
    rng = np.random.default_rng(5)
    tips = np.c_[rng.uniform(160, 620, 12), rng.uniform(20, 460, 12)]
    many = st.measure(left, right, tips)
    for i in range(len(tips)):
        one = st.measure(left, right, tips[i:i + 1])
        for name in ("disparity", "score", "lr_error", "confidence", "ok", "points_cam"):
            assert np.array_equal(getattr(one, name)[0, 0], getattr(many, name)[0, i], equal_nan=True), (name, i)

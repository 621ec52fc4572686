"""Stereo rig: FileStorage YAML round trip, its use by cv2.stereoRectify, projection, palm pose."""

import cv2
import numpy as np
import pytest

from grefit.hand import HandModel
from grefit.rig import PalmPose, StereoRig, default_palm_pose, default_rig


def general_rig():
    """Two different, slightly distorted cameras with a rotated, verged baseline."""
    K1 = np.array([[810.0, 0.0, 322.0], [0.0, 805.0, 236.0], [0.0, 0.0, 1.0]])
    K2 = np.array([[795.0, 0.0, 317.0], [0.0, 798.0, 243.0], [0.0, 0.0, 1.0]])
    D1 = np.array([-0.08, 0.05, 0.001, -0.0005, 0.0])
    D2 = np.array([-0.07, 0.04, -0.0008, 0.0004, 0.0])
    R = cv2.Rodrigues(np.radians([1.0, -3.0, 0.5]))[0]
    T = np.array([-0.0598, 0.0012, 0.0009])
    return StereoRig(K1, D1, K2, D2, R, T, (640, 480))


def test_yaml_round_trip(tmp_path):
    rig = general_rig()
    path = tmp_path / "rig.yaml"
    rig.save(path)
    back = StereoRig.load(path)
    for name in ("K1", "D1", "K2", "D2", "R", "T"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rig, name))
    assert back.image_size == (640, 480)
    assert path.read_text().startswith("%YAML")


def test_yaml_fields_drive_cv2_stereo_rectify(tmp_path):
    rig = general_rig()
    path = tmp_path / "rig.yaml"
    rig.save(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    f = {n: fs.getNode(n).mat() for n in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q", "E", "F")}
    size = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
    fs.release()
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        f["K1"], f["D1"], f["K2"], f["D2"], size, f["R"], f["T"], flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0
    )
    for name, val in zip(("R1", "R2", "P1", "P2", "Q"), (R1, R2, P1, P2, Q)):
        np.testing.assert_allclose(f[name], val, atol=1e-9, err_msg=name)
    # E = [T]x R and the epipolar constraint of F on projected points
    X = np.random.default_rng(0).uniform([-0.1, -0.1, 0.25], [0.1, 0.1, 0.45], (20, 3))
    rect = StereoRig.load(path).rectify()
    ul = cv2.undistortPoints(rig.project(X, "left").reshape(-1, 1, 2), rig.K1, rig.D1, R=rect.R1, P=rect.P1).reshape(-1, 2)
    ur = cv2.undistortPoints(rig.project(X, "right").reshape(-1, 1, 2), rig.K2, rig.D2, R=rect.R2, P=rect.P2).reshape(-1, 2)
    np.testing.assert_allclose(ul[:, 1], ur[:, 1], atol=1e-3)  # rectified rows agree
    # Q reprojects the rectified disparity to the 3-D point (in the rectified left frame)
    d = ul[:, 0] - ur[:, 0]
    Xh = (Q @ np.c_[ul, d, np.ones(len(d))].T).T
    Xr = Xh[:, :3] / Xh[:, 3:]
    np.testing.assert_allclose(Xr, X @ rect.R1.T, atol=1e-5)
    xr = X @ rig.R.T + rig.T
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", xr, f["E"], X), 0.0, atol=1e-10)


def test_rectification_maps_rectify_images():
    rig = general_rig()
    rect = rig.rectify()
    assert rect.map_left[0].shape == (480, 640)
    # a pixel of the rectified image maps back to where the rectified point came from
    X = np.array([[0.02, -0.03, 0.35]])
    u_rect = cv2.undistortPoints(rig.project(X, "left").reshape(1, 1, 2), rig.K1, rig.D1, R=rect.R1, P=rect.P1).ravel()
    i, j = np.rint(u_rect[::-1]).astype(int)
    src = np.array([rect.map_left[0][i, j], rect.map_left[1][i, j]])
    assert np.linalg.norm(src - rig.project(X, "left").ravel()) < 1.0  # within the rounding of (i, j)


def test_project_matches_pinhole_for_zero_distortion():
    rig = default_rig()
    X = np.array([[0.01, -0.02, 0.35], [-0.05, 0.04, 0.30]])
    K = rig.K1
    expect = (X[:, :2] / X[:, 2:]) * [K[0, 0], K[1, 1]] + K[:2, 2]
    np.testing.assert_allclose(rig.project(X, "left"), expect, atol=1e-9)
    Xr = X - rig.camera_center("right")  # R = I
    expect_r = (Xr[:, :2] / Xr[:, 2:]) * [K[0, 0], K[1, 1]] + K[:2, 2]
    np.testing.assert_allclose(rig.project(X, "right"), expect_r, atol=1e-9)


def test_points_at_or_behind_a_camera_have_no_pixel():
    # cv2.projectPoints put a point on the camera plane at the principal point and mirrored one
    # behind the camera into the image
    rig = default_rig()
    X = np.array([[0.1, 0.0, 0.0], [0.1, 0.05, -0.3], [0.01, -0.02, 0.35]])
    uv = rig.project(X, "left")
    assert np.all(np.isnan(uv[:2])) and np.all(np.isfinite(uv[2]))
    # the right camera's plane, not the left's, decides for the right view (R = I: the same z here)
    assert np.all(np.isnan(rig.project(X, "right")[:2]))


def test_default_rig_and_palm_pose():
    rig = default_rig()
    assert rig.image_size == (640, 480)
    assert 0.055 <= rig.baseline <= 0.065
    assert np.allclose(rig.R, np.eye(3))
    palm = default_palm_pose()
    hand = HandModel()
    palm_centre = palm.apply(hand.keypoints(np.zeros(20))[[0, 9]].mean(axis=0))
    assert 0.30 <= palm_centre[2] <= 0.40  # the hand about 35 cm away
    for view in ("left", "right"):  # the flat hand's fingertips are inside both images
        px = rig.project(palm.apply(hand.fingertips(np.zeros(20))), view)
        assert np.all((px > 10) & (px < np.array(rig.image_size) - 10)), view


def test_palm_pose_round_trip(tmp_path):
    R = cv2.Rodrigues(np.array([0.1, -0.2, 0.3]))[0]
    p = PalmPose(R, [0.01, 0.02, 0.33])
    p.save(tmp_path / "p.json")
    q = PalmPose.load(tmp_path / "p.json")
    np.testing.assert_allclose(q.R, R, atol=1e-15)
    np.testing.assert_allclose(q.apply([[0, 0, 0], [1, 0, 0]]), [[0.01, 0.02, 0.33], [0.01 + R[0, 0], 0.02 + R[1, 0], 0.33 + R[2, 0]]])
    with pytest.raises(ValueError):
        PalmPose(np.diag([1.0, 1.0, -1.0]), [0, 0, 0])


def test_palm_pose_file_with_a_key_written_twice_is_refused(tmp_path, capsys):
    # json keeps the last of two like-named keys: the palm would silently sit where the second 't' says
    PalmPose(np.eye(3), [0.0, 0.0, 0.35]).save(tmp_path / "p.json")
    text = (tmp_path / "p.json").read_text()
    (tmp_path / "twice.json").write_text(text.replace('"t":', '"t": [0.0, 0.0, 0.5],\n  "t":', 1))
    assert PalmPose.load(tmp_path / "p.json").t[2] == 0.35
    with pytest.raises(ValueError, match="'t' appears more than once"):
        PalmPose.load(tmp_path / "twice.json")
    from grefit.cli import main

    assert main(["evaluate", "--n", "1", "--palm", str(tmp_path / "twice.json"), "--detector", "oracle", "--quiet"]) == 2
    assert "appears more than once" in capsys.readouterr().err


@pytest.mark.parametrize(
    "text, match",
    [
        ("x: [\n", "not an OpenCV FileStorage"),
        ("%YAML:1.0\n---\nK1: 3\n", "K1"),
        ("hello\n", "not an OpenCV FileStorage"),
        # a word among the numbers: the message was OpenCV's, cut mid-path, naming no field
        ("%YAML:1.0\n---\nK1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ a, 0., 320., 0., 800., "
         "240., 0., 0., 1. ]\n", r"field K1 is not a matrix of numbers \(readRawData can only be used to read plain "
                                 r"sequences of numbers\)$"),
    ],
)
def test_malformed_yaml_is_a_value_error(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        StereoRig.load(path)


def test_missing_fields_are_named(tmp_path):
    good = tmp_path / "good.yaml"
    default_rig().save(good)
    text = good.read_text()
    (tmp_path / "nosize.yaml").write_text(text.replace("image_width", "width"))
    with pytest.raises(ValueError, match="image size"):
        StereoRig.load(tmp_path / "nosize.yaml")
    with pytest.raises(FileNotFoundError):
        StereoRig.load(tmp_path / "absent.yaml")
    with pytest.raises(IsADirectoryError, match="is a directory"):  # synth's OUT_DIR given for its rig.yaml
        StereoRig.load(tmp_path)


def test_project_names_the_points_of_a_wrong_shape():
    with pytest.raises(ValueError, match="points_left_cam"):
        default_rig().project(np.zeros((5, 2)))


@pytest.mark.parametrize("size, message", [
    ("image_size: [ 800, 600 ]\n", None), ("image_size: [ a, b ]\n", "image_size must be two whole numbers"),
    ("image_size: [ 640.5, 480 ]\n", "image_size must be two whole numbers"),
    ("image_size: [ 640, 480, 3 ]\n", "image_size must be two whole numbers"),
    ('image_width: "640"\nimage_height: 480\n', "image_width, image_height must be two whole numbers"),
    ("image_width: 640.5\nimage_height: 480\n", "image_width, image_height must be two whole numbers"),
    ("image_width: 640\n", r"missing image size \(image_height\)"),
    # both spellings, disagreeing: image_size was ignored without a word (a review)
    ("image_width: 640\nimage_height: 480\nimage_size: [ 1280, 720 ]\n",
     r"image_width, image_height \(640x480\) and image_size \(1280x720\) disagree"),
    ("image_width: 800\nimage_height: 600\nimage_size: [ 800, 600 ]\n", None)])
def test_the_image_size_must_be_whole_numbers(tmp_path, size, message):
    # a string's FileNode.real() is DBL_MAX: "[ a, b ]" loaded as a 1.8e308-pixel rig; 640.5 was cut to 640;
    # a non-integer image_width was reported "missing"
    text = tmp_path / "good.yaml"
    default_rig().save(text)
    path = tmp_path / "rig.yaml"
    path.write_text(text.read_text().replace("image_width: 640\nimage_height: 480\n", size))
    if message is None:
        assert StereoRig.load(path).image_size == (800, 600)
    else:
        with pytest.raises(ValueError, match=message):
            StereoRig.load(path)


def test_a_skewed_camera_matrix_is_refused():
    # cv2.projectPoints and cv2.undistortPoints ignore K[0, 1]: such a rig's labels, rectification and
    # triangulation disagreed with its renders (which drew the skew) by s * y / z pixels
    K = np.array([[800.0, 50.0, 320.0], [0, 800.0, 240.0], [0, 0, 1]])
    X = np.array([[0.1, 0.1, 1.0]])
    assert np.allclose(cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, np.zeros(5))[0].ravel(), [400.0, 320.0])
    plain = K.copy()
    plain[0, 1] = 0.0
    with pytest.raises(ValueError, match=r"K2 has a skew K\[0, 1\] = 50"):
        StereoRig(plain, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.06, 0, 0])
    StereoRig(plain, np.zeros(5), plain, np.zeros(5), np.eye(3), [-0.06, 0, 0])


def test_rig_arrays_are_its_own_and_read_only():
    # a rig shared the caller's float64 arrays: editing them later moved the geometry behind the cached
    # rectification and past the constructor's checks
    base = default_rig()
    K1 = np.array(base.K1, float)
    T = np.array(base.T, float)
    rig = StereoRig(K1, base.D1, base.K2, base.D2, base.R, T, base.image_size)
    before = rig.rectify()[2].copy()  # P1
    K1[0, 0] *= 2.0
    T[0] *= 1000.0
    assert rig.K1[0, 0] == base.K1[0, 0] and rig.T[0] == base.T[0]
    np.testing.assert_array_equal(rig.rectify()[2], before)
    for name in ("K1", "D1", "K2", "D2", "R", "T"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(rig, name)[0] = 0.0

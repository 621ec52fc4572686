"""The stereo rig (OpenCV conventions) and the palm placement.

Camera model: OpenCV's pinhole with distortion (``cv2.projectPoints``); pixel
``(u, v)`` has its centre at integer coordinates, ``u`` to the right, ``v``
down; camera frames have ``x`` right, ``y`` down, ``z`` forward (metres).
The left camera frame is the rig's reference frame: a point ``X_l`` there is
``X_r = R · X_l + T`` in the right camera (exactly the ``R, T`` of
``cv2.stereoCalibrate``), so the right camera's centre is ``-Rᵀ T``.

Files are OpenCV FileStorage YAML with ``cv2.stereoCalibrate`` /
``cv2.stereoRectify`` field names: ``K1 D1 K2 D2 R T E F`` plus
``image_width image_height`` and, on writing, the rectification
``R1 R2 P1 P2 Q`` (recomputed, not trusted, on reading).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from psom._io import atomic_path

from ._arrays import float_array, generator, is_real
from ._json import JsonObject

__all__ = [
    "StereoRig",
    "Rectification",
    "PalmPose",
    "default_rig",
    "default_palm_pose",
    "DATA_DIR",
    "DEFAULT_RIG_PATH",
    "DEFAULT_PALM_POSE_PATH",
    "atomic_write",
]

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
DEFAULT_RIG_PATH = DATA_DIR / "rig.yaml"
DEFAULT_PALM_POSE_PATH = DATA_DIR / "palm_pose.json"

_VIEWS = ("left", "right")


def atomic_write(path, write):
    """Write a file atomically: ``write(tmp_path)`` then rename over ``path``.

    Parameters
    ----------
    path : str or Path
        Destination.
    write : callable
        Called with a temporary path in the same folder (same suffix as
        ``path``); it must create that file.
    """
    with atomic_path(path) as tmp:  # psom's: a temporary beside it, renamed on success, removed on failure
        write(tmp)


def _cv_message(e):
    """The informative part of an OpenCV parse error, on one line."""
    cause = e.__cause__ or e.__context__ or e
    text = " ".join(str(cause).split())
    m = re.search(r"\((\d+)\): (.*?)'?$", text)
    if m:
        return f"line {m.group(1)}: {m.group(2)}"
    # "...persistence.cpp:2884: error: (-2:Unspecified error) readRawData can only ... in function 'readRaw'":
    # the message after OpenCV's error code (the last 160 characters cut a source path mid-word)
    m = re.search(r"error: \([^)]*\) (.*?)(?: in function '[^']*')?$", text)
    if m:
        return m.group(1)
    return text[-160:] if text else type(e).__name__


def _skew(t):
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


class Rectification(NamedTuple):
    """Output of :meth:`StereoRig.rectify` (``cv2.stereoRectify`` + remap tables).

    ``map_left`` / ``map_right`` are ``(map1, map2)`` pairs for ``cv2.remap``
    from ``cv2.initUndistortRectifyMap`` (CV_32FC1 x and y maps, (H, W)).
    """

    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    map_left: tuple
    map_right: tuple
    roi_left: tuple
    roi_right: tuple

    def remap(self, image, view="left", interpolation=cv2.INTER_LINEAR):
        """Rectify an image of ``view``: (H, W[, C]) -> (H, W[, C])."""
        m1, m2 = self.map_left if StereoRig._view(view) == "left" else self.map_right  # "Left" is no right view
        return cv2.remap(image, m1, m2, interpolation)


def _points3(points):
    """``points`` as an (N, 3) float array; ValueError naming ``points_left_cam`` for other shapes."""
    P = float_array(points, "points_left_cam")
    if P.ndim not in (1, 2) or P.shape[-1] != 3:
        raise ValueError(f"points_left_cam must have shape (N, 3) (or (3,) for one point), got {P.shape}")
    return P.reshape(-1, 3)


def _image_size(image_size, name="image_size"):
    """``(width, height)`` as two positive ints; ``ValueError`` naming ``name`` otherwise."""
    try:
        w, h = image_size
        if isinstance(w, (str, bytes)) or isinstance(h, (str, bytes)):
            raise TypeError
        w_f, h_f = float(w), float(h)
        wi, hi = int(w_f), int(h_f)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be (width, height) in pixels, got {image_size!r}") from None
    if wi != w_f or hi != h_f or wi <= 0 or hi <= 0:
        raise ValueError(f"{name} must be two positive whole numbers of pixels, got {image_size!r}")
    return wi, hi


def check_camera_matrix(K, name):
    """``ValueError`` naming ``name`` unless the (3, 3) ``K`` is ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, fx, fy > 0."""
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError(f"{name} needs positive focal lengths fx, fy (pixels), got {K[0, 0]:g}, {K[1, 1]:g}")
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
        raise ValueError(f"{name} is not a camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")


def distortion_coefficients(d, name):
    """OpenCV distortion coefficients as a flat float array; ``ValueError`` naming ``name`` for a count
    OpenCV does not take (4, 5, 8, 12, 14) or non-finite entries.

    An empty ``d`` is no distortion (five zeros), as OpenCV reads an empty vector.
    """
    d = float_array(d, name).ravel()
    if d.size == 0:  # Renderer.render_camera took it as none before its check; so do cv2.projectPoints & co.
        return np.zeros(5)
    if d.size not in (4, 5, 8, 12, 14):
        raise ValueError(f"{name} must have 4, 5, 8, 12 or 14 coefficients, got {d.size}")
    if not np.all(np.isfinite(d)):
        raise ValueError(f"{name} has non-finite entries")
    return d


def _frozen(a):
    """A read-only copy of ``a``: a rig's arrays shared with the caller, or edited in place, changed the
    geometry behind its cached rectification (and past its checks) without a word."""
    a = np.array(a, dtype=np.float64, copy=True)
    a.flags.writeable = False
    return a


#: Longest stereo baseline accepted, metres: longer ones are taken for T given in millimetres or centimetres.
MAX_BASELINE_M = 3.0
#: Farthest hand placement accepted (PalmPose.t), metres: farther ones are taken for millimetres.
MAX_PALM_DISTANCE_M = 10.0


class StereoRig:
    """Two calibrated cameras.

    Parameters
    ----------
    K1, K2 : array_like, shape (3, 3)
        Camera matrices of the left and right camera, pixels.
    D1, D2 : array_like, shape (k,)
        OpenCV distortion coefficients (k in 4, 5, 8, 12, 14; zeros or empty: none).
    R : array_like, shape (3, 3)
        Rotation left camera -> right camera.
    T : array_like, shape (3,)
        Translation left camera -> right camera, metres (a baseline over
        :data:`MAX_BASELINE_M` is refused as millimetres or centimetres).
    image_size : (int, int)
        ``(width, height)`` in pixels.

    The attributes ``K1 D1 K2 D2 R T`` are read-only copies (the
    rectification is cached for them): build a new rig for another geometry.
    """

    def __init__(self, K1, D1, K2, D2, R, T, image_size=(640, 480)):
        self.K1 = self._mat(K1, (3, 3), "K1")
        self.K2 = self._mat(K2, (3, 3), "K2")
        self.D1 = self._dist(D1, "D1")
        self.D2 = self._dist(D2, "D2")
        self.R = self._mat(R, (3, 3), "R")
        self.T = self._mat(T, (3,), "T")
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6) or np.linalg.det(self.R) < 0:
            raise ValueError("R is not a rotation matrix")
        for name, K in (("K1", self.K1), ("K2", self.K2)):
            check_camera_matrix(K, name)
            if K[0, 1] != 0.0:  # cv2.projectPoints / undistortPoints / stereoRectify drop it, the renderer did not
                raise ValueError(f"{name} has a skew K[0, 1] = {K[0, 1]:g}; OpenCV's camera model (projection, "
                                 "rectification, triangulation) has none: calibrate with it fixed at 0")
        if not np.linalg.norm(self.T) > 1e-6:
            raise ValueError(f"T is zero: the two cameras coincide, a stereo rig needs a baseline (got {self.T.tolist()})")
        if np.linalg.norm(self.T) > MAX_BASELINE_M:
            # cv2.stereoCalibrate gives T in the calibration target's unit, often mm: a 60 m "baseline" then
            # made every fingertip's disparity miss the working range, and nothing was found without a word
            raise ValueError(f"T is in metres: a baseline of {np.linalg.norm(self.T):g} m is longer than "
                             f"{MAX_BASELINE_M:g} m (calibrated in millimetres or centimetres? divide T by 1000 or 100)")
        self.image_size = _image_size(image_size)
        self._rect = None

    @staticmethod
    def _mat(a, shape, name):
        a = float_array(a, name)
        if a.size != int(np.prod(shape)):
            raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
        a = a.reshape(shape)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} has non-finite entries")
        return _frozen(a)

    @staticmethod
    def _dist(d, name):
        return _frozen(distortion_coefficients(d, name))

    # -- geometry -------------------------------------------------------------
    @property
    def width(self):
        return self.image_size[0]

    @property
    def height(self):
        return self.image_size[1]

    @property
    def baseline(self):
        """Distance between the camera centres, metres."""
        return float(np.linalg.norm(self.T))

    @property
    def E(self):
        """Essential matrix ``[T]× R`` (3, 3)."""
        return _skew(self.T) @ self.R

    @property
    def F(self):
        """Fundamental matrix ``K2⁻ᵀ E K1⁻¹`` (3, 3), normalised to ``F[2, 2] = 1`` when possible."""
        F = np.linalg.inv(self.K2).T @ self.E @ np.linalg.inv(self.K1)
        return F / F[2, 2] if abs(F[2, 2]) > 1e-12 else F

    def K(self, view="left"):
        """Camera matrix (3, 3) of ``view``."""
        return self.K1 if self._view(view) == "left" else self.K2

    def D(self, view="left"):
        """Distortion coefficients (k,) of ``view``."""
        return self.D1 if self._view(view) == "left" else self.D2

    def extrinsics(self, view="left"):
        """``(R, t)`` mapping left-camera points into ``view``'s camera frame."""
        if self._view(view) == "left":
            return np.eye(3), np.zeros(3)
        return self.R, self.T

    def camera_center(self, view="left"):
        """Centre of ``view``'s camera in the left camera frame (3,), metres."""
        R, t = self.extrinsics(view)
        return -R.T @ t

    @staticmethod
    def _view(view):
        if view not in _VIEWS:
            raise ValueError(f"view must be 'left' or 'right', got {view!r}")
        return view

    def to_view(self, points_left_cam, view="left"):
        """Left-camera points (N, 3) -> the same points in ``view``'s camera frame (N, 3)."""
        P = _points3(points_left_cam)
        R, t = self.extrinsics(view)
        return P @ R.T + t

    def project(self, points_left_cam, view="left"):
        """Project left-camera points into ``view`` (``cv2.projectPoints``, with distortion).

        Parameters
        ----------
        points_left_cam : array_like, shape (N, 3)
            Points in the left camera frame, metres.
        view : {"left", "right"}

        Returns
        -------
        ndarray, shape (N, 2)
            Pixel coordinates ``(u, v)``; NaN for points at or behind the
            view's camera plane (z <= 0 there), which ``cv2.projectPoints``
            mirrors into the image (or puts at the principal point).
        """
        P = _points3(points_left_cam)
        if len(P) == 0:
            return np.zeros((0, 2))
        R, t = self.extrinsics(view)
        rvec = cv2.Rodrigues(R)[0]
        uv, _ = cv2.projectPoints(P, rvec, t.reshape(3, 1), self.K(view), self.D(view))
        uv = uv.reshape(-1, 2)
        behind = (P @ np.asarray(R, float).T + np.asarray(t, float).reshape(1, 3))[:, 2] <= 0
        uv[behind] = np.nan
        return uv

    def rectify(self, alpha=0.0):
        """``cv2.stereoRectify`` and the rectification maps (cached per ``alpha``).

        Parameters
        ----------
        alpha : float
            Free scaling parameter of ``cv2.stereoRectify`` (0: only valid
            pixels, 1: all source pixels; -1: OpenCV's default).

        Returns
        -------
        Rectification
            ``R1, R2, P1, P2, Q, map_left, map_right, roi_left, roi_right``.
        """
        # a string was OpenCV's overload-resolution traceback, 2 or NaN passed on without a word
        if not is_real(alpha) or not (alpha == -1 or 0 <= alpha <= 1):
            raise ValueError(f"alpha must be a number in [0, 1] (or -1, OpenCV's default), got {alpha!r}")
        alpha = float(alpha)
        if self._rect is not None and self._rect[0] == alpha:
            return self._rect[1]
        R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
            self.K1, self.D1, self.K2, self.D2, self.image_size, self.R, self.T.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha,
        )
        maps = [
            cv2.initUndistortRectifyMap(K, D, Rr, P, self.image_size, cv2.CV_32FC1)
            for K, D, Rr, P in ((self.K1, self.D1, R1, P1), (self.K2, self.D2, R2, P2))
        ]
        rect = Rectification(R1, R2, P1, P2, Q, tuple(maps[0]), tuple(maps[1]), tuple(roi1), tuple(roi2))
        self._rect = (alpha, rect)
        return rect

    # -- files ----------------------------------------------------------------
    def save(self, path):
        """Write OpenCV FileStorage YAML (atomically): K1 D1 K2 D2 R T E F, image size, R1 R2 P1 P2 Q."""
        path = Path(path)
        rect = self.rectify()

        def write(tmp):
            fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
            try:
                fs.writeComment("GREFIT stereo rig; lengths in metres; X_right = R X_left + T (cv2.stereoCalibrate)")
                fs.write("image_width", self.width)
                fs.write("image_height", self.height)
                for name in ("K1", "K2", "R"):
                    fs.write(name, getattr(self, name))
                for name in ("D1", "D2"):
                    fs.write(name, getattr(self, name).reshape(1, -1))
                fs.write("T", self.T.reshape(3, 1))
                fs.write("E", self.E)
                fs.write("F", self.F)
                for name in ("R1", "R2", "P1", "P2", "Q"):
                    fs.write(name, getattr(rect, name))
            finally:
                fs.release()
            # FileStorage fails silently (a full disk left an empty rig file, renamed into place)
            if "\nQ: !!opencv-matrix" not in Path(tmp).read_text(errors="replace"):  # the last field is not there
                raise OSError(f"could not write {path} (is the disk full?)")

        atomic_write(path, write)

    @classmethod
    def load(cls, path):
        """Read a rig from OpenCV FileStorage YAML (or XML/JSON FileStorage).

        Raises
        ------
        FileNotFoundError
            The file does not exist.
        IsADirectoryError
            ``path`` is a folder.
        ValueError
            The file is not FileStorage, or lacks / has bad ``K1 D1 K2 D2 R T``
            or image size (the message names the field).
        """
        path = Path(path)
        if path.is_dir():  # "not found" misled where a folder (e.g. synth's OUT_DIR) was given for its rig.yaml
            raise IsADirectoryError(f"rig file is a directory: {path} (give the YAML file inside it)")
        if not path.is_file():
            raise FileNotFoundError(f"rig file not found: {path}")
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except (cv2.error, SystemError) as e:
            raise ValueError(f"{path}: not an OpenCV FileStorage YAML file ({_cv_message(e)})") from None
        try:
            if not fs.isOpened() or not fs.root().isMap():
                raise ValueError(f"{path}: not an OpenCV FileStorage YAML file")
            vals = {}
            for name in ("K1", "D1", "K2", "D2", "R", "T"):
                node = fs.getNode(name)
                try:
                    m = node.mat() if node.isMap() else None
                except (cv2.error, SystemError) as e:  # a non-number among its data: name the field
                    raise ValueError(f"{path}: field {name} is not a matrix of numbers ({_cv_message(e)})") from None
                if m is None:
                    raise ValueError(f"{path}: missing or non-matrix field {name}")
                vals[name] = m
            size = cls._read_size(fs, path)
        except (cv2.error, SystemError) as e:
            raise ValueError(f"{path}: malformed FileStorage ({_cv_message(e)})") from None
        finally:
            fs.release()
        try:
            return cls(image_size=size, **vals)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None

    @staticmethod
    def _read_size(fs, path):
        w, h = fs.getNode("image_width"), fs.getNode("image_height")
        node = fs.getNode("image_size")
        if w.empty() != h.empty():
            raise ValueError(f"{path}: missing image size ({'image_width' if w.empty() else 'image_height'})")
        if w.empty() and node.empty():
            raise ValueError(f"{path}: missing image size (image_width and image_height)")

        def whole(vals, what):
            # a string's real() is DBL_MAX and int() cuts 640.5 to 640: neither may pass as a size
            if len(vals) != 2 or any(v is None or not np.isfinite(v) or v != int(v) for v in vals):
                raise ValueError(f"{path}: {what} must be two whole numbers of pixels (width, height)")
            return int(vals[0]), int(vals[1])

        sizes = {}
        if not w.empty():
            sizes["image_width, image_height"] = whole(
                [n.real() if n.isInt() or n.isReal() else None for n in (w, h)], "image_width, image_height")
        if not node.empty():
            if node.isSeq():
                vals = [n.real() if n.isInt() or n.isReal() else None for n in map(node.at, range(node.size()))]
            else:
                m = node.mat()
                vals = [] if m is None else m.ravel().tolist()
            sizes["image_size"] = whole(vals, "image_size")
        if len(set(sizes.values())) > 1:  # both given: the second was ignored without a word (a review)
            (a, sa), (b, sb) = sizes.items()
            raise ValueError(f"{path}: {a} ({sa[0]}x{sa[1]}) and {b} ({sb[0]}x{sb[1]}) disagree")
        return next(iter(sizes.values()))

    def __repr__(self):
        f = self.K1[0, 0]
        return f"StereoRig({self.width}x{self.height}, f={f:.1f}px, baseline={self.baseline * 100:.2f}cm)"


def default_rig():
    """The committed default rig, ``data/rig.yaml``."""
    return StereoRig.load(DEFAULT_RIG_PATH)


class PalmPose:
    """Placement of the hand frame in the left camera frame: ``X_cam = R · X_hand + t``.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Rotation hand -> left camera.
    t : array_like, shape (3,)
        Hand-frame origin (the wrist) in the left camera frame, metres (more
        than :data:`MAX_PALM_DISTANCE_M` away is refused as millimetres).
    """

    def __init__(self, R, t):
        self.R = float_array(R, "PalmPose.R")
        self.t = float_array(t, "PalmPose.t")
        if self.R.size != 9:
            raise ValueError(f"PalmPose.R must have shape (3, 3), got {self.R.shape}")
        if self.t.size != 3:
            raise ValueError(f"PalmPose.t must have shape (3,), got {self.t.shape}")
        self.R, self.t = self.R.reshape(3, 3), self.t.reshape(3)
        if not np.all(np.isfinite(self.R)):
            raise ValueError("PalmPose.R has non-finite entries")
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6) or np.linalg.det(self.R) < 0:
            raise ValueError("PalmPose.R is not a rotation matrix")
        if not np.all(np.isfinite(self.t)):
            raise ValueError("PalmPose.t has non-finite entries")
        if np.linalg.norm(self.t) > MAX_PALM_DISTANCE_M:  # t = [5, 95, 370] put the hand 370 m away, unseen
            raise ValueError(f"PalmPose.t is in metres: the hand {np.linalg.norm(self.t):g} m from the camera is "
                             f"farther than {MAX_PALM_DISTANCE_M:g} m (millimetres given?)")

    @property
    def matrix(self):
        """(4, 4) homogeneous transform hand -> left camera."""
        M = np.eye(4)
        M[:3, :3] = self.R
        M[:3, 3] = self.t
        return M

    def apply(self, points_hand):
        """Hand-frame points (..., 3) -> left-camera points (..., 3), metres."""
        P = float_array(points_hand, "points_hand")
        if P.ndim == 0 or P.shape[-1] != 3:
            raise ValueError(f"points_hand must have shape (..., 3), got {P.shape}")
        return P @ self.R.T + self.t

    def perturbed(self, rng, rot_deg=10.0, shift_m=0.02):
        """A random nearby pose: rotation by up to ``rot_deg`` about a random
        axis through the wrist, shift uniform in ``±shift_m`` per axis.
        ``rng``: a numpy Generator or an integer seed."""
        rng = generator(rng)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = np.radians(rng.uniform(-rot_deg, rot_deg))
        dR = cv2.Rodrigues(axis * ang)[0]
        return PalmPose(self.R @ dR, self.t + rng.uniform(-shift_m, shift_m, size=3))

    def to_dict(self):
        return {
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "frame": "hand -> left camera: X_cam = R X_hand + t",
            "units": "metres",
        }

    @classmethod
    def from_dict(cls, d):
        try:
            return cls(d["R"], d["t"])
        except (KeyError, TypeError) as e:
            raise ValueError(f"palm pose needs 'R' (3x3) and 't' (3): {e}") from None

    def save(self, path):
        """Write JSON (atomically)."""
        d = self.to_dict()
        rows = ",\n    ".join(json.dumps(r) for r in d["R"])
        text = (
            f'{{\n  "R": [\n    {rows}\n  ],\n  "t": {json.dumps(d["t"])},\n'
            f'  "frame": {json.dumps(d["frame"])},\n  "units": "metres"\n}}\n'
        )
        atomic_write(path, lambda tmp: Path(tmp).write_text(text))

    @classmethod
    def load(cls, path):
        """Read JSON written by :meth:`save`; ``ValueError`` on malformed input."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"palm pose file not found: {path}")
        try:
            # -sig: an editor's byte-order mark
            d = json.loads(path.read_text(encoding="utf-8-sig"), object_pairs_hook=JsonObject)
        except (json.JSONDecodeError, RecursionError) as e:  # RecursionError: lists nested too deep for json
            raise ValueError(f"{path}: invalid JSON ({e})") from None
        if not isinstance(d, dict):
            raise ValueError(f"{path}: expected a JSON object with 'R' and 't'")
        if d.repeated:  # json kept the last of the two silently
            raise ValueError(f"{path}: {d.repeated[0]!r} appears more than once")
        try:
            return cls.from_dict(d)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None

    def __repr__(self):
        return f"PalmPose(t={np.round(self.t, 4).tolist()} m)"


def default_palm_pose():
    """The committed default palm placement, ``data/palm_pose.json``."""
    return PalmPose.load(DEFAULT_PALM_POSE_PATH)

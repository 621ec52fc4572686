"""Off-screen rendering of the hand model with moderngl on EGL.

One OpenGL context per process (:func:`gl_context`), created on first use and
shared by every :class:`Renderer`. Mesa is selected through
``__EGL_VENDOR_LIBRARY_FILENAMES`` (set here if unset), so that hosts with and
without a GPU give the same images.

Projection: OpenCV pinhole from the camera matrix ``K``; a pixel ``(u, v)``
of the output has its centre at integer ``(u, v)``, exactly as
``cv2.projectPoints`` (the half-pixel offset of OpenGL's pixel centres is in
the projection matrix). The NDC ``y`` axis is mapped to image ``v`` so that
the framebuffer read back row by row is already top-down. Cameras with
non-zero distortion are rendered as a larger pinhole canvas and resampled
through the distortion model (``cv2.undistortPoints`` of every output pixel).

Outputs per view (:class:`RenderOutput`): RGB (uint8), depth = camera ``Z``
in metres (``inf`` on background), segment ids (uint8, 0 background, 1 palm,
2–16 phalanges as in :mod:`grefit.mesh`). Backgrounds are drawn at infinity
(the same image in both views of a rig).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import cv2
import numpy as np

from ._arrays import is_whole
from .hand import HandModel
from .mesh import SKIN_RGB, mesh_arrays

__all__ = [
    "Renderer",
    "RenderOutput",
    "RenderStyle",
    "RenderError",
    "gl_context",
    "projection_from_K",
    "DEBIAN_PACKAGES",
]

DEBIAN_PACKAGES = ("libegl1", "libgl1", "libegl-mesa0", "libgl1-mesa-dri")
_MESA_VENDOR = "/usr/share/glvnd/egl_vendor.d/50_mesa.json"
_NEAR, _FAR = 0.02, 20.0
_CONTEXT = None
_CONTEXT_PID = None


class RenderError(RuntimeError):
    """Off-screen OpenGL is unavailable (the message names what to install)."""


def gl_context():
    """The process-wide moderngl standalone EGL context (created once).

    An OpenGL context does not survive ``fork``: a child forked after the
    parent created its context gets a :class:`RenderError` (use the
    ``spawn`` or ``forkserver`` start method, or render only in the workers).

    Raises
    ------
    RenderError
        EGL or OpenGL cannot be opened; names the Debian packages to install.
    """
    global _CONTEXT, _CONTEXT_PID
    if _CONTEXT is not None and _CONTEXT_PID != os.getpid():
        raise RenderError(
            f"the GL context belongs to process {_CONTEXT_PID}, this is a forked child ({os.getpid()}): "
            "use the multiprocessing start method 'spawn' or 'forkserver', or render only in the workers"
        )
    if _CONTEXT is None:
        if os.path.exists(_MESA_VENDOR):
            os.environ.setdefault("__EGL_VENDOR_LIBRARY_FILENAMES", _MESA_VENDOR)
        try:
            import moderngl

            _CONTEXT = moderngl.create_standalone_context(backend="egl", require=330)
            _CONTEXT_PID = os.getpid()
        except Exception as e:  # missing libEGL / libGL / Mesa driver, no EGL device
            pkgs = " ".join(DEBIAN_PACKAGES)
            raise RenderError(
                f"off-screen OpenGL (EGL) is unavailable ({type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else 'no detail'}); "
                f"install the Debian packages: sudo apt-get install {pkgs}"
            ) from e
    return _CONTEXT


def projection_from_K(K, width, height, near=_NEAR, far=_FAR):
    """OpenGL projection (4, 4) reproducing OpenCV pinhole pixels.

    Camera frame as OpenCV (x right, y down, z forward). Window coordinates
    ``x_w = u + 0.5``, ``y_w = v + 0.5`` where ``(u, v)`` is the OpenCV pixel
    (so row 0 of the read-back framebuffer is image row 0).

    Parameters
    ----------
    K : array_like, shape (3, 3)
    width, height : int
        Framebuffer size, pixels.
    near, far : float
        Clip distances, metres.

    Returns
    -------
    ndarray, shape (4, 4) float64
        ``clip = P @ [x, y, z, 1]`` (column-vector convention).
    """
    K = np.asarray(K, dtype=float)
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    W, H = float(width), float(height)
    P = np.zeros((4, 4))
    P[0, 0] = 2 * fx / W
    P[0, 1] = 2 * s / W
    P[0, 2] = (2 * (cx + 0.5) - W) / W
    P[1, 1] = 2 * fy / H
    P[1, 2] = (2 * (cy + 0.5) - H) / H
    P[2, 2] = (far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = 1.0
    return P


@dataclass(frozen=True)
class RenderStyle:
    """Appearance of a rendered view.

    Parameters
    ----------
    skin_rgb : tuple of 3 floats in [0, 1]
        Albedo of the skin.
    light_dir : tuple of 3 floats
        Direction towards the key light, camera frame (normalised here).
    ambient : float
        Ambient light fraction in [0, 1].
    background : {"plain", "noise", "clutter"}
        Plain colour, a smooth random noise texture, or random shapes.
    background_rgb : tuple of 3 floats in [0, 1]
        Colour of the plain background (and the mean of the others).
    noise_sigma : float
        Standard deviation of additive Gaussian sensor noise, 8-bit units.
    blur_sigma : float
        Gaussian blur standard deviation, pixels (0: none).
    specular : float
        Strength of a Blinn-Phong highlight.
    seed : int
        Seed of the background and noise.
    """

    skin_rgb: tuple = SKIN_RGB
    light_dir: tuple = (-0.3, -0.5, -1.0)
    ambient: float = 0.35
    background: str = "plain"
    background_rgb: tuple = (0.16, 0.18, 0.22)
    noise_sigma: float = 0.0
    blur_sigma: float = 0.0
    specular: float = 0.15
    seed: int = 0

    def __post_init__(self):
        from ._arrays import float_array, is_real, is_whole

        if self.background not in ("plain", "noise", "clutter"):
            raise ValueError(f"background must be plain, noise or clutter, got {self.background!r}")
        # each was drawn as given: skin_rgb (200, 150, 120) in 8-bit units as a white hand, a negative
        # noise_sigma as none, a zero light_dir as NaN shading, a negative seed numpy's error at the first noise
        for name in ("skin_rgb", "background_rgb", "light_dir"):
            v = float_array(getattr(self, name), name)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be three finite numbers, got {getattr(self, name)!r}")
            if name != "light_dir" and not np.all((v >= 0) & (v <= 1)):
                raise ValueError(f"{name} must be three numbers in [0, 1] (not 0-255), got {getattr(self, name)!r}")
            if name == "light_dir" and not np.linalg.norm(v) > 0:
                raise ValueError(f"light_dir must be a direction (not zero), got {self.light_dir!r}")
        if not is_real(self.ambient) or not 0 <= self.ambient <= 1:
            raise ValueError(f"ambient must be a fraction in [0, 1], got {self.ambient!r}")
        for name in ("noise_sigma", "blur_sigma", "specular"):
            v = getattr(self, name)
            if not is_real(v) or not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if not is_whole(self.seed) or self.seed < 0:
            raise ValueError(f"seed must be a whole number >= 0, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))  # 3.0: numpy's generators take integers only

    @classmethod
    def random(cls, rng, **overrides):
        """A random style for training data: skin tone, light, background, noise, blur.

        ``rng``: a numpy Generator or a seed; ``overrides``: fields set as given.
        """
        from ._arrays import generator

        rng = generator(rng)  # None or a seed was "'int' object has no attribute 'uniform'"
        tone = rng.uniform(0.0, 1.0)
        skin = np.array([0.95, 0.78, 0.67]) * (1 - tone) + np.array([0.45, 0.30, 0.22]) * tone
        light = rng.normal(size=3) * [0.6, 0.6, 0.3] + [0.0, -0.3, -1.0]
        kw = dict(
            skin_rgb=tuple(np.clip(skin * rng.uniform(0.9, 1.1, 3), 0, 1)),
            light_dir=tuple(light),
            ambient=float(rng.uniform(0.2, 0.5)),
            background=str(rng.choice(["plain", "noise", "clutter"])),
            background_rgb=tuple(rng.uniform(0.05, 0.6, 3)),
            noise_sigma=float(rng.uniform(0.0, 6.0)),
            blur_sigma=float(rng.choice([0.0, rng.uniform(0.3, 1.2)])),
            specular=float(rng.uniform(0.0, 0.3)),
            seed=int(rng.integers(2**31)),
        )
        kw.update(overrides)
        return cls(**kw)


@dataclass
class RenderOutput:
    """One rendered view.

    Attributes
    ----------
    rgb : ndarray, shape (H, W, 3) uint8
    depth : ndarray, shape (H, W) float32, or None
        Camera ``Z`` in metres; ``inf`` where nothing was drawn (None when
        not asked for).
    ids : ndarray, shape (H, W) uint8
        Segment id: 0 background, 1 palm, 2–16 phalanges.
    """

    rgb: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    meta: dict = field(default_factory=dict)


_VERTEX = """
#version 330
uniform mat4 model[16];
uniform mat4 proj;
in vec3 in_pos;
in vec3 in_nrm;
in float in_seg;
out vec3 v_pos;
out vec3 v_nrm;
flat out int v_seg;
void main() {
    int s = int(in_seg + 0.5);
    vec4 p = model[s] * vec4(in_pos, 1.0);
    v_pos = p.xyz;
    v_nrm = mat3(model[s]) * in_nrm;
    v_seg = s;
    gl_Position = proj * p;
}
"""

_FRAGMENT = """
#version 330
uniform vec3 skin;
uniform vec3 light_dir;
uniform float ambient;
uniform float specular;
in vec3 v_pos;
in vec3 v_nrm;
flat in int v_seg;
layout(location = 0) out vec4 out_rgba;
layout(location = 1) out float out_inv_z;
void main() {
    vec3 n = normalize(v_nrm);
    vec3 view = normalize(-v_pos);
    if (dot(n, view) < 0.0) n = -n;
    float diff = max(dot(n, light_dir), 0.0);
    vec3 h = normalize(light_dir + view);
    float spec = specular * pow(max(dot(n, h), 0.0), 24.0);
    float rim = 0.08 * pow(1.0 - max(dot(n, view), 0.0), 2.0);
    vec3 c = skin * (ambient + (1.0 - ambient) * diff) + vec3(spec + rim);
    out_rgba = vec4(clamp(c, 0.0, 1.0), float(v_seg + 1) / 255.0);
    out_inv_z = 1.0 / v_pos.z;
}
"""


class _Canvas:
    """Framebuffer of one size: RGBA8 (RGB + segment id in alpha), R32F 1/Z, depth buffer."""

    def __init__(self, ctx, size):
        self.size = size
        self.rgba = ctx.renderbuffer(size, components=4, dtype="f1")
        self.inv_z = ctx.renderbuffer(size, components=1, dtype="f4")
        self.depth = ctx.depth_renderbuffer(size)
        self.fbo = ctx.framebuffer(color_attachments=[self.rgba, self.inv_z], depth_attachment=self.depth)


class Renderer:
    """Renders the hand model into the cameras of a rig.

    Parameters
    ----------
    width, height : int
        Default image size (the rig's ``image_size`` is used when rendering
        through a rig).
    hand : HandModel, optional
        The kinematic hand (default 185 mm).
    """

    def __init__(self, width=640, height=480, hand=None):
        from .rig import _image_size

        self.size = _image_size((width, height), "width, height")
        from ._arrays import instance_of

        self.hand = instance_of(hand, HandModel, "hand", optional=True) or HandModel()  # 185 failed in grefit.mesh
        self.ctx = gl_context()
        # the largest framebuffer the GL offers (Mesa's llvmpipe: 16384)
        info = self.ctx.info
        self.max_size = int(min(info.get("GL_MAX_RENDERBUFFER_SIZE", 16384), *info.get("GL_MAX_VIEWPORT_DIMS", (16384,))))
        self._check_size(self.size, "width, height")
        self.prog = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        pos, nrm, seg, faces = mesh_arrays(self.hand)
        self.n_triangles = len(faces)
        data = np.hstack([pos, nrm, seg[:, None]]).astype("f4")
        self.vbo = self.ctx.buffer(data.tobytes())
        self.ibo = self.ctx.buffer(faces.astype("u4").tobytes())
        self.vao = self.ctx.vertex_array(
            self.prog, [(self.vbo, "3f 3f 1f", "in_pos", "in_nrm", "in_seg")], index_buffer=self.ibo
        )
        self._canvases = {}
        self._distortion_maps = {}
        self._backgrounds = {}

    # -- low level ------------------------------------------------------------
    def _check_size(self, size, name):
        if max(size) > self.max_size:
            raise ValueError(f"{name} {size[0]}x{size[1]} is larger than this OpenGL can render "
                             f"({self.max_size} pixels on a side)")

    def _canvas(self, size):
        if size not in self._canvases:
            self._canvases[size] = _Canvas(self.ctx, size)
        return self._canvases[size]

    def _raster(self, cam_frames, K, size, style, depth=True):
        """Draw segment frames (16, 4, 4) (segment -> camera) with pinhole ``K``; depth None unless ``depth``."""
        w, h = size
        # canvases come in steps of 64 pixels so that windows of many sizes share a few of them
        canvas = self._canvas((-(-w // 64) * 64, -(-h // 64) * 64))
        canvas.fbo.use()
        self.ctx.viewport = (0, 0, w, h)
        canvas.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0, viewport=(0, 0, w, h))
        self.ctx.enable(self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
        self.ctx.front_face = "cw"  # the v-down projection mirrors the winding
        self.prog["model"].write(np.ascontiguousarray(cam_frames.transpose(0, 2, 1), dtype="f4").tobytes())
        self.prog["proj"].write(projection_from_K(K, w, h).T.astype("f4").tobytes())
        light = np.asarray(style.light_dir, dtype=float)
        self.prog["light_dir"].value = tuple(light / np.linalg.norm(light))
        self.prog["skin"].value = tuple(float(c) for c in style.skin_rgb)
        self.prog["ambient"].value = float(style.ambient)
        self.prog["specular"].value = float(style.specular)
        self.vao.render()
        vp = (0, 0, w, h)
        rgba = np.frombuffer(canvas.fbo.read(viewport=vp, components=4, attachment=0), np.uint8).reshape(h, w, 4)
        z = None
        if depth:
            inv_z = np.frombuffer(canvas.fbo.read(viewport=vp, components=1, attachment=1, dtype="f4"),
                                  np.float32).reshape(h, w)
            with np.errstate(divide="ignore"):
                z = np.reciprocal(inv_z)  # background: 1/0 = inf
        return cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB), z, cv2.extractChannel(rgba, 3)

    def _distortion_map(self, K, D, size):
        """Pinhole canvas (K', size') and remap tables for a distorted camera."""
        key = (K.tobytes(), D.tobytes(), size)
        if key not in self._distortion_maps:
            w, h = size
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            pix = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
            xy = cv2.undistortPoints(pix, K, D).reshape(h, w, 2)
            fx, fy = K[0, 0], K[1, 1]
            lo = np.floor(np.array([fx * xy[..., 0].min(), fy * xy[..., 1].min()])) - 2
            hi = np.ceil(np.array([fx * xy[..., 0].max(), fy * xy[..., 1].max()])) + 2
            Kc = np.array([[fx, K[0, 1], -lo[0]], [0, fy, -lo[1]], [0, 0, 1.0]])
            csize = (int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1)
            mx = (fx * xy[..., 0] + K[0, 1] * xy[..., 1] + Kc[0, 2]).astype(np.float32)
            my = (fy * xy[..., 1] + Kc[1, 2]).astype(np.float32)
            self._distortion_maps[key] = (Kc, csize, mx, my)
        return self._distortion_maps[key]

    def _background(self, style, size):
        key = (style.background, style.background_rgb, style.seed * (style.background != "plain"), size)
        if key not in self._backgrounds:
            if len(self._backgrounds) > 64:
                self._backgrounds.clear()
            self._backgrounds[key] = _make_background(style, size)
        return self._backgrounds[key]

    # -- public ---------------------------------------------------------------
    def render_camera(self, angles_deg, K, cam_from_hand, image_size=None, D=None, style=None, rng=None,
                      window=None, depth=True):
        """Render the posed hand into an arbitrary camera.

        Parameters
        ----------
        angles_deg : array_like, shape (20,)
            Joint angles, degrees (used as given).
        K : array_like, shape (3, 3)
            Camera matrix, pixels.
        cam_from_hand : array_like, shape (4, 4)
            Hand frame -> camera frame (OpenCV axes), metres.
        image_size : (int, int), optional
            ``(width, height)``; default the renderer's size.
        D : array_like, shape (k,), optional
            OpenCV distortion coefficients, k in 4, 5, 8, 12, 14 (default, or empty: none).
        style : RenderStyle, optional
        rng : numpy.random.Generator or int, optional
            Source of sensor noise, or its seed (default: seeded from ``style.seed``).
        window : (int, int, int, int), optional
            ``(x0, y0, width, height)``: render only this rectangle of the
            image, pixels (clipped to the image).  The output is the
            rectangle's size and equals that part of the whole image (within
            one grey level where the rasteriser's rounding differs, and but
            for the sensor noise, drawn for the window, and the blur within a
            few sigma of the window's edge); much cheaper for small windows
            without lens distortion.
        depth : bool
            Read the depth map back too (False: ``depth`` is None; saves a
            read-back when only the image is wanted).

        Returns
        -------
        RenderOutput
        """
        from ._arrays import float_array, generator
        from .rig import _image_size, check_camera_matrix, distortion_coefficients

        style = RenderStyle() if style is None else style
        if not isinstance(style, RenderStyle):
            raise TypeError(f"style must be a RenderStyle or None, got {type(style).__name__}")
        size = self.size if image_size is None else _image_size(image_size)
        self._check_size(size, "image_size")
        K = float_array(K, "K")
        M = float_array(cam_from_hand, "cam_from_hand")
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"K must be a finite (3, 3) camera matrix, got shape {K.shape}")
        check_camera_matrix(K, "K")  # a zero or negative focal length rendered an empty or mirrored image
        if M.shape != (4, 4) or not np.all(np.isfinite(M)):
            raise ValueError(f"cam_from_hand must be a finite (4, 4) transform, got shape {M.shape}")
        a = self.hand._as_batch(angles_deg)[0]
        if a.shape[0] != 1:
            raise ValueError(f"angles_deg must have shape (20,): one posture per render, got {np.shape(angles_deg)}")
        frames = M @ self.hand.forward(a)[0]
        # 3 coefficients reached an OpenCV assertion, NaN a float-to-int error
        D = np.zeros(5) if D is None else distortion_coefficients(D, "D")
        if rng is not None:  # a seed was an AttributeError ('int' object has no attribute 'normal')
            rng = generator(rng)
        x0, y0, x1, y1 = _window_box(window, size)
        if np.any(D != 0):  # the distortion remap needs the whole canvas: render it all, keep the window
            Kc, csize, mx, my = self._distortion_map(K, D, size)
            self._check_size(csize, "the undistorted canvas of image_size")
            rgb, z, ids = self._raster(frames, Kc, csize, style, depth)
            rgb = cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            z = None if z is None else _remap_depth(z, ids, mx, my)
            ids = cv2.remap(ids, mx, my, cv2.INTER_NEAREST, borderValue=0)
            if window is not None:
                rgb, ids = (np.ascontiguousarray(a[y0:y1, x0:x1]) for a in (rgb, ids))
                z = None if z is None else np.ascontiguousarray(z[y0:y1, x0:x1])
        else:
            Kw = K.copy()
            Kw[0, 2] -= x0
            Kw[1, 2] -= y0
            rgb, z, ids = self._raster(frames, Kw, (x1 - x0, y1 - y0), style, depth)
        rgb = self._finish(rgb, ids, style, size, rng, (x0, y0, x1, y1))
        return RenderOutput(rgb=rgb, depth=z, ids=ids)

    def render(self, angles_deg, rig, view="left", palm_pose=None, style=None, rng=None, window=None, depth=True):
        """Render one view of a stereo rig.

        Parameters
        ----------
        angles_deg : array_like, shape (20,)
            Joint angles, degrees (used as given).
        rig : StereoRig
        view : {"left", "right"}
        palm_pose : PalmPose, optional
            Hand -> left camera (default ``data/palm_pose.json``).
        style : RenderStyle, optional
        rng : numpy.random.Generator or int, optional
            Source of sensor noise, or its seed.
        window : (int, int, int, int), optional
            ``(x0, y0, width, height)``: only this rectangle of the image
            (see :meth:`render_camera`).
        depth : bool
            Read the depth map back too (False: ``depth`` is None).

        Returns
        -------
        RenderOutput
            Images of size ``rig.image_size`` (or of the window).
        """
        from ._arrays import instance_of
        from .rig import PalmPose, StereoRig, default_palm_pose

        instance_of(rig, StereoRig, "rig")
        palm_pose = instance_of(palm_pose, PalmPose, "palm_pose", optional=True) or default_palm_pose()
        R, t = rig.extrinsics(view)
        view_from_left = np.eye(4)
        view_from_left[:3, :3], view_from_left[:3, 3] = R, t
        return self.render_camera(
            angles_deg, rig.K(view), view_from_left @ palm_pose.matrix, rig.image_size,
            D=rig.D(view), style=style, rng=rng, window=window, depth=depth,
        )

    def _finish(self, rgb, ids, style, size, rng, box):
        """Composite over the background (of the whole image ``size``, cut to ``box``), blur, add sensor noise."""
        x0, y0, x1, y1 = box
        out = rgb  # a fresh array from _raster or cv2.remap
        cv2.copyTo(self._background(style, size)[y0:y1, x0:x1], (ids == 0).view(np.uint8), out)
        if style.blur_sigma > 0:
            out = cv2.GaussianBlur(out, (0, 0), style.blur_sigma)
        if style.noise_sigma > 0:
            rng = rng if rng is not None else np.random.default_rng(style.seed)
            noise = rng.normal(0.0, style.noise_sigma, size=out.shape).astype(np.float32)
            out = np.clip(out.astype(np.float32) + noise, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(out)


def _window_box(window, size):
    """``window`` (x0, y0, width, height) or None -> its corners (x0, y0, x1, y1) clipped to the image ``size``."""
    w, h = size
    if window is None:
        return 0, 0, w, h
    try:
        values = tuple(window)
    except TypeError:
        values = ()
    # whole pixels: int() cut 10.7 to 10 without a word
    if len(values) != 4 or not all(is_whole(v) for v in values):
        raise ValueError(f"window must be (x0, y0, width, height) in whole pixels, got {window!r}")
    x0, y0, ww, wh = (int(v) for v in values)
    x1, y1 = min(w, x0 + ww), min(h, y0 + wh)
    x0, y0 = max(0, x0), max(0, y0)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"window {tuple(window)} lies outside the {w}x{h} image or is empty")
    return x0, y0, x1, y1


def _remap_depth(depth, ids, mx, my):
    """Resample depth: bilinear where all contributing pixels are foreground, else nearest."""
    fg = (ids > 0).astype(np.float32)
    finite = np.where(fg > 0, depth, np.float32(0.0))
    weight = cv2.remap(fg, mx, my, cv2.INTER_LINEAR, borderValue=0.0)
    lin = cv2.remap(finite, mx, my, cv2.INTER_LINEAR, borderValue=0.0)
    near = cv2.remap(depth, mx, my, cv2.INTER_NEAREST, borderValue=float("inf"))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(weight > 0.999, lin / weight, near).astype(np.float32)


def _make_background(style, size):
    """Background image (H, W, 3) uint8: plain, a smooth noise texture or random clutter."""
    w, h = size
    rng = np.random.default_rng(style.seed)
    base = np.array(style.background_rgb, dtype=np.float32) * 255.0
    if style.background == "plain":
        return np.full((h, w, 3), np.round(base), np.uint8)
    if style.background == "noise":
        img = np.zeros((h, w, 3), np.float32)
        for cells, amp in ((4, 60.0), (16, 35.0), (64, 20.0)):
            small = rng.normal(0.0, 1.0, size=(cells * h // w + 1, cells, 3)).astype(np.float32)
            img += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
        return np.clip(base + img, 0, 255).astype(np.uint8)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = np.clip(base, 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(15, 40))):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        kind = rng.integers(3)
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        if kind == 0:
            cv2.rectangle(img, (x, y), (x + int(rng.integers(10, w // 3)), y + int(rng.integers(10, h // 3))), colour, -1)
        elif kind == 1:
            cv2.circle(img, (x, y), int(rng.integers(5, h // 5)), colour, -1, lineType=cv2.LINE_AA)
        else:
            end = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.line(img, (x, y), end, colour, int(rng.integers(1, 8)), lineType=cv2.LINE_AA)
    return img

"""Local stereo at the fingertips: 3-D tips from the disparity at each tip.

Two ways to the disparity (:data:`STEREO_MODES`): the tip found in both views
by the detector (:meth:`TipStereo.triangulate_pairs`: the difference of the
rectified x coordinates, with an epipolar-row and a depth-range check), or
template matching round the left-view tip (:meth:`TipStereo.measure`, below).

For each fingertip detected in the left image the local disparity is
measured along its epipolar line (Nölker & Ritter: "the local stereo
disparity around the five finger tips"):

1. The tip pixel is mapped into the rectified left image (``cv2.stereoRectify``
   of the rig).  Only the rows and columns a match needs are rectified
   (``cv2.remap`` on sub-maps); a rig whose rectification is the identity
   (the default rig) is read directly.
2. A template around the tip is matched along the same rows of the rectified
   right image over the disparities of the working depth range by weighted
   zero-mean normalised cross-correlation (the score of ``cv2.matchTemplate``'s
   ``TM_CCOEFF_NORMED`` with a weight mask), all tips of a batch at once
   through FFTs along the rows.
3. Sub-pixel refinement: a parabola through the score peak, then Gauss-Newton
   steps of a 1-D Lucas-Kanade alignment with gain and bias, the band shifted
   by the Fourier shift theorem (no interpolation bias towards whole pixels).
4. Left-right check: the matched right patch is matched back along the left
   rows; the back disparity must agree within ``lr_tol`` pixels.
5. Triangulation through ``Q``, then from the rectified back into the left
   camera frame (``R1ᵀ``); :func:`to_hand` moves points into the hand frame.

Occlusion edges.  A fingertip sits on the boundary between the finger and
whatever lies behind it, so a template centred on it is partly background,
and the background has another disparity.  The template is therefore weighted
by adaptive support weights (Yoon & Kweon 2006): a pixel counts by its colour
similarity to the finger, sampled ``inset`` pixels inside the tip, and by its
distance from the tip, so background pixels of another colour hardly count.
"Inside" is the image direction from the tip towards the rest of the hand,
given per tip (the pipeline passes the projected palm centre), else the
direction towards the colours unlike the template's border.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import scipy.fft as sfft

from ._arrays import flag_array, float_array, instance_of, is_real, whole_number

__all__ = ["TipStereo", "StereoMeasurement", "to_hand", "to_camera", "depth_range_for", "EPIPOLAR_PX", "STEREO_MODES",
           "DEFAULT_STEREO_MODE"]

_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
#: Least weighted grey-level variance (levels^2: a standard deviation of half a level) of a right-view window
#: for its correlation score to mean anything; flatter windows score 0.
_FLAT_VAR = 0.25

#: :meth:`TipStereo.triangulate_pairs`: the largest row disagreement (pixels) of a
#: tip located in both rectified views.  Measured on 200 rendered postures (CNN
#: tips in both views): 3 px kept 881 tips at 0.99 mm end to end, 2 px 867 at
#: 0.97 mm (max 8.8), 1 px 802 at 0.93 mm.
EPIPOLAR_PX = 2.0

#: Where the stereo stage's disparity comes from.  ``tips``: the detector
#: locates each tip in both views and the pair is triangulated (the detector
#: is trained to find the pole of the fingertip's cap, the same 3-D point in
#: either view, so the occlusion edge does not bias the depth); ``template``:
#: a template round the left-view tip is matched along the epipolar line;
#: ``fused``: both, the PSOMs weighing the two measurements of each tip in one
#: query.  Measured on 200 rendered postures with CNN tips: ``tips`` 867 tips
#: at 0.97 mm end to end (max 8.8 mm), ``fused`` 865 at 0.93 mm (max 8.8),
#: ``template`` 692 at 1.58 mm (max 12.6).
STEREO_MODES = ("tips", "fused", "template")
DEFAULT_STEREO_MODE = "tips"


@dataclass
class StereoMeasurement:
    """What :meth:`TipStereo.measure` returns (a batch axis B, then the tips).

    Attributes
    ----------
    points_cam : (B, n, 3) float
        Fingertips in the left camera frame, metres; NaN where not ok.
    disparity : (B, n) float
        Rectified disparity, pixels (NaN where not measured).
    score : (B, n) float
        Peak weighted normalised correlation of the match (NaN: not measured).
    lr_error : (B, n) float
        Disagreement of the left-right check, pixels.
    ok : (B, n) bool
        A disparity passed the checks (texture, score, left-right, range).
    confidence : (B, n) float in [0, 1]
        0 where not ok; else grows with the score and the match's distinctness.
    rectified_px : (B, n, 2) float
        The tips in the rectified left image.
    """

    points_cam: np.ndarray
    disparity: np.ndarray
    score: np.ndarray
    lr_error: np.ndarray
    ok: np.ndarray
    confidence: np.ndarray
    rectified_px: np.ndarray


def _palm_pose(palm_pose):
    """``palm_pose`` checked: None was "'NoneType' object has no attribute 't'"."""
    from .rig import PalmPose

    return instance_of(palm_pose, PalmPose, "palm_pose")


def _pose_and_points(points, palm_pose, name):
    """``palm_pose`` checked and ``points`` as a float (..., 3) array; TypeError / ValueError naming them.

    ((5, 2) points were numpy's broadcast error.)
    """
    _palm_pose(palm_pose)
    P = float_array(points, name, kinds="biuf")
    if P.ndim == 0 or P.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {P.shape}")
    return P


def to_hand(points_cam, palm_pose):
    """Left-camera points (..., 3) -> hand frame (..., 3): ``R^T (X - t)``."""
    P = _pose_and_points(points_cam, palm_pose, "points_cam")
    return (P - palm_pose.t) @ palm_pose.R


def to_camera(points_hand, palm_pose):
    """Hand-frame points (..., 3) -> left camera frame (..., 3): ``R X + t``."""
    P = _pose_and_points(points_hand, palm_pose, "points_hand")
    return P @ palm_pose.R.T + palm_pose.t


def depth_range_for(palm_pose, reach=0.22, near=0.08):
    """Depths (near, far) in metres that a hand at ``palm_pose`` can occupy.

    ``reach``: the farthest any fingertip gets from the wrist (a 185 mm hand
    reaches about 0.19 m), so the hand lies within that distance of the palm
    placement's depth; never nearer than ``near``.
    """
    z = float(_palm_pose(palm_pose).t[2])
    if not z + reach > near:
        raise ValueError(f"palm_pose puts the hand behind the left camera (palm depth t z = {z:g} m): no depth to search")
    return max(near, z - reach), z + reach


def _rows(a, k, name):
    """(N, k) (or one (k,) row) as a float (N, k) array; ``ValueError`` naming ``name`` for other shapes.

    A plain reshape read e.g. (4, 3) points as six pixels without a word.
    """
    x = float_array(a, name, kinds="biuf")
    if x.ndim not in (1, 2) or x.shape[-1] != k:
        raise ValueError(f"{name} must have shape (N, {k}) (or ({k},) for one), got {x.shape}")
    return x.reshape(-1, k)


def _per_tip(a, B, nt, name, dtype=bool):
    """A per-tip array of shape (n,) or (B, n) broadcast to (B, n); ``ValueError`` naming ``name`` otherwise."""
    x = flag_array(a, name) if dtype is bool else np.asarray(a, dtype=dtype)
    if x.shape not in ((nt,), (B, nt)):
        raise ValueError(f"{name} must have shape (n,) or (B, n) = ({B}, {nt}), got {x.shape}")
    return np.broadcast_to(x, (B, nt))


class TipStereo:
    """Local disparity measurement at given left-image points.

    Parameters
    ----------
    rig : grefit.rig.StereoRig
    half : int
        Template half size: templates are ``(2 half + 1)`` pixels square.
    depth_range : (float, float)
        Nearest and farthest depth searched, metres.
    lr_tol : float
        Left-right check tolerance, pixels.
    min_score : float
        Least peak correlation accepted.
    color_sigma : float or None
        Colour scale of the support weights (RGB units); ``None``: plain
        Gaussian weights.
    inset : float
        How far inside the tip (pixels, along the inward direction) the
        finger's reference colour is sampled.
    lk_iter : int
        Lucas-Kanade refinement steps (0: parabola only).
    min_texture : float
        Least weighted grey-level standard deviation of a template; flatter
        templates are not matched.
    near_margin : float >= 0
        If > 0, of the correlation peaks within this margin of the best one
        the one of the largest disparity (the nearest surface) is taken; 0
        (the default) takes the best peak.
    fallback_half : int or None
        Tips whose match fails the checks are tried again with templates of
        this half size (a smaller template straddles fewer occlusion edges).
    min_uniqueness : float
        Least margin of the best correlation over the best other local
        maximum along the line (ambiguous matches are refused).
    """

    def __init__(self, rig, half=5, depth_range=(0.15, 1.5), lr_tol=1.0, min_score=0.6,
                 color_sigma=30.0, inset=4.0, lk_iter=4, min_texture=2.0, near_margin=0.0, fallback_half=3,
                 min_uniqueness=0.05):
        from .rig import StereoRig

        self.rig = instance_of(rig, StereoRig, "rig")
        self.rect = rig.rectify()
        P1, P2 = self.rect.P1, self.rect.P2
        self.fB = float(-P2[0, 3])  # f * baseline
        if self.fB <= 0:
            raise ValueError("the rig's right camera must lie to the right of the left one (rectified)")
        self.doff = float(P1[0, 2] - P2[0, 2])  # principal-point disparity offset (0 with CALIB_ZERO_DISPARITY)
        self.half = whole_number(half, "half")  # 5.5 was cut to 5
        if self.half < 2:
            raise ValueError(f"half must be >= 2, got {half!r}")
        try:
            zmin, zmax = (float(v) for v in depth_range)
        except (TypeError, ValueError):
            raise ValueError(f"depth_range must be (near, far) in metres, got {depth_range!r}") from None
        if not 0 < zmin < zmax < np.inf:
            raise ValueError(f"depth_range must be 0 < near < far, got {depth_range!r}")
        self.depth_range = (zmin, zmax)
        self.d_lo = int(np.floor(max(0.0, self.fB / zmax + self.doff))) - 2
        self.d_hi = int(np.ceil(self.fB / zmin + self.doff)) + 2
        # a string was float()'s message; NaN or a negative tolerance refused every match without a word
        for name, v, least in (("lr_tol", lr_tol, 0.0), ("inset", inset, 0.0), ("min_texture", min_texture, 0.0),
                               ("near_margin", near_margin, 0.0), ("min_uniqueness", min_uniqueness, 0.0),
                               ("min_score", min_score, -1.0)):
            if not is_real(v) or not np.isfinite(v) or v < least:
                raise ValueError(f"{name} must be a finite number >= {least:g}, got {v!r}")
        if color_sigma is not None and (not is_real(color_sigma) or not color_sigma > 0 or not np.isfinite(color_sigma)):
            raise ValueError(f"color_sigma must be a positive number or None, got {color_sigma!r}")
        self.lr_tol = float(lr_tol)
        self.min_score = float(min_score)
        self.color_sigma = None if color_sigma is None else float(color_sigma)
        self.inset = float(inset)
        self.lk_iter = whole_number(lk_iter, "lk_iter")
        if self.lk_iter < 0:
            raise ValueError(f"lk_iter must be >= 0, got {lk_iter!r}")
        self.min_texture = float(min_texture)
        self.near_margin = float(near_margin)
        self.min_uniqueness = float(min_uniqueness)
        self.fallback = None
        if fallback_half is not None and whole_number(fallback_half, "fallback_half") != self.half:
            self.fallback = TipStereo(rig, half=fallback_half, depth_range=depth_range, lr_tol=lr_tol,
                                      min_score=min_score, color_sigma=color_sigma, inset=inset, lk_iter=lk_iter,
                                      min_texture=min_texture, near_margin=near_margin, fallback_half=None,
                                      min_uniqueness=min_uniqueness)
        self.width, self.height = rig.image_size
        n = 2 * self.half + 1
        self.n = n
        self.band_width = min(self.width, n + (self.d_hi - self.d_lo))
        # circular correlation is exact at the valid positions once nfft >= band width
        self.nfft = sfft.next_fast_len(self.band_width, real=True)
        self._maps = {"left": self.rect.map_left, "right": self.rect.map_right}
        self.identity = all(self._is_identity(m) for m in self._maps.values())
        self.Q = self.rect.Q
        self.R1 = self.rect.R1
        k = self.half
        yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
        self._xx, self._yy = xx.astype(np.float32), yy.astype(np.float32)
        self._gauss = np.exp(-(xx ** 2 + yy ** 2) / (2.0 * (0.6 * k) ** 2)).astype(np.float32)
        self._border = np.zeros((n, n), bool)
        self._border[[0, -1], :] = True
        self._border[:, [0, -1]] = True

    def _is_identity(self, maps):
        mx, my = maps
        h, w = mx.shape
        gx = np.arange(w, dtype=np.float32)[None, :]
        gy = np.arange(h, dtype=np.float32)[:, None]
        return float(np.abs(mx - gx).max()) < 1e-3 and float(np.abs(my - gy).max()) < 1e-3

    # -- geometry -------------------------------------------------------------

    def rectify_points(self, px, view="left"):
        """Pixels (N, 2) of ``view``'s image -> its rectified pixels (N, 2)."""
        view = self.rig._view(view)  # anything but "left" was taken for the right camera
        p = _rows(px, 2, "px").reshape(-1, 1, 2)
        if p.shape[0] == 0:
            return np.zeros((0, 2))
        if self.identity:
            return p.reshape(-1, 2).copy()
        if view == "left":
            out = cv2.undistortPoints(p, self.rig.K1, self.rig.D1, R=self.R1, P=self.rect.P1)
        else:
            out = cv2.undistortPoints(p, self.rig.K2, self.rig.D2, R=self.rect.R2, P=self.rect.P2)
        return out.reshape(-1, 2)

    def triangulate(self, rect_px, disparity):
        """Rectified left pixels (N, 2) and disparities (N,) -> left camera frame points (N, 3)."""
        x = _rows(rect_px, 2, "rect_px")
        d = float_array(disparity, "disparity", kinds="biuf").reshape(-1)
        if d.shape != (len(x),):
            raise ValueError(f"disparity must hold one number per point ({len(x)}), got shape {np.shape(disparity)}")
        h = np.c_[x, d, np.ones_like(d)] @ self.Q.T
        Xr = h[:, :3] / h[:, 3:4]
        return Xr @ self.R1  # R1 rotates camera -> rectified: X_cam = R1^T X_rect

    def disparity_of(self, points_cam):
        """Expected rectified disparity (N,) of left-camera points (N, 3)."""
        P = _rows(points_cam, 3, "points_cam") @ self.R1.T
        return self.fB / P[:, 2] + self.doff

    # -- measurement ----------------------------------------------------------

    def triangulate_pairs(self, left_px, right_px, valid=None, epipolar_px=EPIPOLAR_PX):
        """3-D tips from the same tips located in both images (no image matching).

        The disparity is the difference of the two rectified x coordinates.
        A pair counts (``ok``) when both pixels are finite, their rectified
        rows agree within ``epipolar_px`` (a tip found on another finger in
        one view seldom lies on the same row) and the disparity lies in the
        working depth range.

        Parameters
        ----------
        left_px, right_px : (n, 2) or (B, n, 2) float
            Tip pixels in the (unrectified) left and right images; NaN: none.
        valid : (n,) or (B, n) bool, optional
            Pairs to use (default: all finite ones).
        epipolar_px : float
            Largest row disagreement of the rectified pair, pixels.

        Returns
        -------
        StereoMeasurement
            ``lr_error`` holds the row disagreement (pixels), ``score`` is NaN
            and ``confidence`` is 1 where ``ok``.
        """
        lp = float_array(left_px, "left_px", kinds="biuf")
        rp = float_array(right_px, "right_px", kinds="biuf")
        if lp.shape != rp.shape or lp.shape[-1:] != (2,) or lp.ndim not in (2, 3):
            raise ValueError(f"left_px and right_px must both have shape (n, 2) or (B, n, 2), "
                             f"got {lp.shape} and {rp.shape}")
        if not is_real(epipolar_px) or not epipolar_px > 0:  # "2" was a str-int comparison TypeError
            raise ValueError(f"epipolar_px must be a positive number of pixels, got {epipolar_px!r}")
        B = 1 if lp.ndim == 2 else lp.shape[0]
        if lp.ndim == 2:
            lp, rp = lp[None], rp[None]
        nt = lp.shape[1]
        sel = np.all(np.isfinite(lp), axis=2) & np.all(np.isfinite(rp), axis=2)
        if valid is not None:
            sel &= _per_tip(valid, B, nt, "valid", dtype=bool)
        out = StereoMeasurement(np.full((B, nt, 3), np.nan), np.full((B, nt), np.nan), np.full((B, nt), np.nan),
                                np.full((B, nt), np.nan), np.zeros((B, nt), bool), np.zeros((B, nt)),
                                np.full((B, nt, 2), np.nan))
        if not np.any(sel):
            return out
        rl = self.rectify_points(lp[sel])
        rr = self.rectify_points(rp[sel], view="right")
        d = rl[:, 0] - rr[:, 0]
        dy = np.abs(rl[:, 1] - rr[:, 1])
        ok = (dy <= epipolar_px) & (d >= self.fB / self.depth_range[1] + self.doff) & (
            d <= self.fB / self.depth_range[0] + self.doff)
        out.rectified_px[sel] = rl
        out.disparity[sel] = d
        out.lr_error[sel] = dy
        out.ok[sel] = ok
        out.confidence[sel] = ok.astype(float)
        good = out.ok
        out.points_cam[good] = self.triangulate(out.rectified_px[good], out.disparity[good])
        return out

    def measure(self, left_rgb, right_rgb, tips_left_px, valid=None, inward_px=None, disparity_range=None):
        """Measure fingertips in one stereo pair or a batch of pairs.

        Parameters
        ----------
        left_rgb, right_rgb : (H, W, 3) or (B, H, W, 3) uint8
            The (unrectified) camera images.
        tips_left_px : (n, 2) or (B, n, 2) float
            Tip pixels in the left image (x right, y down); NaN: none.
        valid : (n,) or (B, n) bool, optional
            Tips to measure (default: all finite ones).
        inward_px : (2,), (B, 2) or (B, n, 2), optional
            A left-image point towards which each tip's finger lies (e.g. the
            projected palm centre); default: from the template's colours.
        disparity_range : (n, 2) or (B, n, 2) float, optional
            Per tip, the least and the greatest rectified disparity (pixels)
            the match may have, within the rig's working range (e.g. from
            the tip found in the right image too); NaN: no limit.

        Returns
        -------
        StereoMeasurement (batch axis B, also for a single pair)
        """
        L = np.asarray(left_rgb)
        Rimg = np.asarray(right_rgb)
        if L.ndim == 3:
            L, Rimg = L[None], Rimg[None]
        if L.shape != Rimg.shape or L.ndim != 4 or L.shape[-1] != 3:
            raise ValueError(f"left_rgb and right_rgb must be matching (H, W, 3) or (B, H, W, 3) images, "
                             f"got {L.shape} and {Rimg.shape}")
        if L.dtype != np.uint8 or Rimg.dtype != np.uint8:
            raise ValueError(f"left_rgb and right_rgb must be uint8 images, got {L.dtype} and {Rimg.dtype}")
        if (L.shape[2], L.shape[1]) != (self.width, self.height):
            raise ValueError(f"images are {L.shape[2]}x{L.shape[1]} but the rig is {self.width}x{self.height}")
        B = L.shape[0]
        tips = float_array(tips_left_px, "tips_left_px", kinds="biuf")
        if tips.ndim == 2 and B == 1:
            tips = tips[None]
        if tips.ndim != 3 or tips.shape[0] != B or tips.shape[2] != 2:
            raise ValueError(f"tips_left_px must have shape (n, 2) for one pair or (B, n, 2) = ({B}, n, 2) "
                             f"for {B} pairs, got {tips.shape}")
        nt = tips.shape[1]
        sel = np.all(np.isfinite(tips), axis=2)
        if valid is not None:
            sel &= _per_tip(valid, B, nt, "valid", dtype=bool)
        rect = np.full((B, nt, 2), np.nan)
        rect[sel] = self.rectify_points(tips[sel])
        inward = None
        if inward_px is not None:
            inw = float_array(inward_px, "inward_px", kinds="biuf")
            if inw.shape not in ((2,), (B, 2), (B, nt, 2)):
                raise ValueError(f"inward_px must have shape (2,), (B, 2) or (B, n, 2) = ({B}, {nt}, 2), got {inw.shape}")
            inw = np.broadcast_to(inw.reshape((1, 1, 2) if inw.size == 2 else (B, -1, 2)), (B, nt, 2))
            inward = np.full((B, nt, 2), np.nan)
            inward[sel] = self.rectify_points(inw[sel])
        k, H, W = self.half, self.height, self.width
        xi = np.where(sel, np.round(rect[..., 0]), 0).astype(int)
        yi = np.where(sel, np.round(rect[..., 1]), 0).astype(int)
        sel &= (yi >= k) & (yi < H - k) & (xi >= k) & (xi < W - k)
        bidx, tidx = np.nonzero(sel)
        out = StereoMeasurement(np.full((B, nt, 3), np.nan), np.full((B, nt), np.nan), np.full((B, nt), np.nan),
                                np.full((B, nt), np.nan), np.zeros((B, nt), bool), np.zeros((B, nt)), rect)
        if bidx.size == 0:
            return out
        limits = None
        if disparity_range is not None:
            dr = float_array(disparity_range, "disparity_range", kinds="biuf")
            if dr.shape not in ((B, nt, 2),) + (((nt, 2),) if B == 1 else ()):
                raise ValueError(f"disparity_range must have shape (B, n, 2) = ({B}, {nt}, 2), got {dr.shape}")
            limits = dr.reshape(B, nt, 2)[bidx, tidx]
        d, score, lr, conf, ok = self._match(L, Rimg, bidx, xi[bidx, tidx], yi[bidx, tidx],
                                             None if inward is None else inward[bidx, tidx] - rect[bidx, tidx],
                                             limits)
        out.disparity[bidx, tidx] = d
        out.score[bidx, tidx] = score
        out.lr_error[bidx, tidx] = lr
        out.confidence[bidx, tidx] = conf
        out.ok[bidx, tidx] = ok
        if self.fallback is not None:
            retry = sel & ~out.ok
            if np.any(retry):
                m2 = self.fallback.measure(L, Rimg, tips, valid=retry, inward_px=inward_px,
                                           disparity_range=disparity_range)
                take = retry & m2.ok
                for name in ("disparity", "score", "lr_error", "confidence", "ok"):
                    getattr(out, name)[take] = getattr(m2, name)[take]
        good = out.ok
        if np.any(good):
            out.points_cam[good] = self.triangulate(rect[good], out.disparity[good])
        return out

    # -- internals ----------------------------------------------------------

    def _gather(self, images, view, bidx, r0, c0, width):
        """Rectified patches (T, n, width, 3) uint8: rows r0..r0+n, columns c0..c0+width."""
        n = self.n
        out = np.empty((bidx.size, n, width, 3), np.uint8)
        if self.identity:
            for j in range(bidx.size):
                out[j] = images[bidx[j], r0[j]:r0[j] + n, c0[j]:c0[j] + width]
        else:
            mx, my = self._maps[view]
            for j in range(bidx.size):
                sl = (slice(r0[j], r0[j] + n), slice(c0[j], c0[j] + width))
                out[j] = cv2.remap(images[bidx[j]], mx[sl], my[sl], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out

    def _support(self, tmpl_rgb, direction):
        """Adaptive support weights (T, n, n) of the colour templates, normalised to sum 1."""
        T = tmpl_rgb.shape[0]
        k = self.half
        g = np.broadcast_to(self._gauss, (T,) + self._gauss.shape)
        if self.color_sigma is None:
            w = g.copy()
        else:
            t = tmpl_rgb.astype(np.float32)
            if direction is None:
                direction = np.full((T, 2), np.nan)
            direction = np.array(direction, dtype=np.float64)
            lost = ~np.all(np.isfinite(direction), axis=1) | (np.hypot(direction[:, 0], direction[:, 1]) < 1e-6)
            if np.any(lost):
                # towards the colours unlike the border's median colour
                bord = np.median(t[:, self._border], axis=1)  # (T, 3)
                dist = np.linalg.norm(t - bord[:, None, None, :], axis=3)
                s = dist.sum(axis=(1, 2)) + 1e-6
                v = np.stack([(dist * self._xx).sum(axis=(1, 2)), (dist * self._yy).sum(axis=(1, 2))], axis=1) / s[:, None]
                direction[lost] = v[lost]
            nv = np.hypot(direction[:, 0], direction[:, 1])
            unit = np.where(nv[:, None] > 1e-3, direction / np.maximum(nv, 1e-12)[:, None], 0.0)
            q = np.clip(np.round(k + self.inset * unit).astype(int), 0, 2 * k)
            ref = t[np.arange(T), q[:, 1], q[:, 0]]  # (T, 3)
            dc = np.linalg.norm(t - ref[:, None, None, :], axis=3)
            w = g * np.exp(-dc / self.color_sigma)
        return (w / w.sum(axis=(1, 2), keepdims=True)).astype(np.float32)

    def _ncc(self, band, tmpl, w):
        """Weighted ZNCC of templates (T, n, n) along bands (T, n, Wb): scores (T, Wb - n + 1), band spectra."""
        n, N = self.n, self.nfft
        npos = band.shape[2] - n + 1
        band = band.astype(np.float32)
        tmpl = tmpl.astype(np.float32)
        mt = (tmpl * w).sum(axis=(1, 2), keepdims=True)
        tz = tmpl - mt
        var_t = (w * tz * tz).sum(axis=(1, 2))
        Fb = sfft.rfft(np.concatenate([band, band * band], axis=1), N, axis=2)
        Ft = np.conj(sfft.rfft(np.concatenate([w * tz, w], axis=1), N, axis=2))
        Fb1, Fb2 = Fb[:, :n], Fb[:, n:]
        prods = np.stack([(Fb1 * Ft[:, :n]).sum(axis=1), (Fb1 * Ft[:, n:]).sum(axis=1), (Fb2 * Ft[:, n:]).sum(axis=1)], axis=1)
        num, s1, s2 = np.moveaxis(sfft.irfft(prods, N, axis=2)[:, :, :npos], 1, 0)
        var_b = s2.astype(np.float64) - s1.astype(np.float64) ** 2
        # a flat window (a plain background, saturated skin) has no correlation with anything: its variance
        # and the numerator are float32 round-off (~0.015 grey levels^2 for 8-bit bands), and their ratio
        # gave scores of 10-1000 that outranked the true match; so below _FLAT_VAR the score is 0
        flat = var_b < _FLAT_VAR
        score = num / np.sqrt(np.maximum(var_b, _FLAT_VAR) * np.maximum(var_t, 1e-6)[:, None])
        return np.clip(np.where(flat, 0.0, score), -1.0, 1.0), var_t.astype(np.float64)

    def _match(self, L, R, bidx, xi, yi, direction, limits=None):
        n, k, W = self.n, self.half, self.width
        T = bidx.size
        Wb = self.band_width
        r0 = yi - k
        tmpl_rgb = self._gather(L, "left", bidx, r0, xi - k, n)
        w = self._support(tmpl_rgb, direction)
        tmpl = tmpl_rgb.astype(np.float32) @ _LUMA
        # right band: the template's columns shifted by d_lo..d_hi
        c0 = np.clip(xi - k - self.d_hi, 0, W - Wb)
        band = self._gather(R, "right", bidx, r0, c0, Wb).astype(np.float32) @ _LUMA
        scores, var_t = self._ncc(band, tmpl, w)
        npos = scores.shape[1]
        dpos = (xi - k)[:, None] - (c0[:, None] + np.arange(npos)[None, :])  # disparity of each position
        allowed = (dpos >= self.d_lo) & (dpos <= self.d_hi)
        if limits is not None:
            with np.errstate(invalid="ignore"):
                allowed &= ~(dpos < limits[:, :1]) & ~(dpos > limits[:, 1:])
        scores = np.where(allowed, scores, -np.inf)
        j = np.argmax(scores, axis=1)
        ar = np.arange(T)
        best = scores[ar, j]
        if self.near_margin > 0:
            # occlusion: of the peaks nearly as good as the best, the nearest surface (largest disparity)
            peak = np.zeros_like(scores, dtype=bool)
            peak[:, 1:-1] = (scores[:, 1:-1] >= scores[:, :-2]) & (scores[:, 1:-1] >= scores[:, 2:])
            cand = peak & (scores >= (best - self.near_margin)[:, None])
            first = np.argmax(cand, axis=1)  # band index grows as disparity falls
            j = np.where(cand.any(axis=1), first, j)
            best = scores[ar, j]
        inner = (j > 0) & (j < npos - 1) & np.isfinite(best)
        jm, jp = np.clip(j - 1, 0, npos - 1), np.clip(j + 1, 0, npos - 1)
        sm, sp = scores[ar, jm], scores[ar, jp]
        if limits is not None:  # the best on the edge of the allowed range is no peak inside it
            inner &= np.isfinite(sm) & np.isfinite(sp)
        with np.errstate(invalid="ignore", divide="ignore"):  # -inf - -inf where a whole range is refused
            den = sm - 2 * best + sp
            off = np.where(inner & (den < 0), 0.5 * (sm - sp) / den, 0.0)
        off = np.clip(np.nan_to_num(off), -0.5, 0.5)
        # band position x (in columns) holds the template's first column: d = xi - k - c0 - x
        pos = j + off
        if self.lk_iter > 0:
            pos = self._refine(band, tmpl, w, pos)
        d = (xi - k - c0) - pos
        # distinctness: the best score against the best one outside +-3 positions
        # uniqueness: the best against the best other local maximum of the scores
        peak = np.zeros(scores.shape, bool)
        peak[:, 1:-1] = (scores[:, 1:-1] >= scores[:, :-2]) & (scores[:, 1:-1] > scores[:, 2:])
        near = np.abs(np.arange(npos)[None, :] - j[:, None]) <= 2
        others = np.where(peak & ~near & np.isfinite(scores), scores, -np.inf)
        second = others.max(axis=1)
        # left-right check: the right patch at the match, searched back along the left rows
        xr = np.round(xi - d).astype(int)
        inside = (xr >= k) & (xr < W - k) & np.isfinite(d)
        xr = np.where(inside, xr, k)
        tmpl_r = self._gather(R, "right", bidx, r0, xr - k, n).astype(np.float32) @ _LUMA
        lc0 = np.clip(xr - k + self.d_lo, 0, W - Wb)
        lband = self._gather(L, "left", bidx, r0, lc0, Wb).astype(np.float32) @ _LUMA
        sb, _ = self._ncc(lband, tmpl_r, w)
        if limits is not None:  # the way back obeys the same limits
            db = (lc0 + k - xr)[:, None] + np.arange(sb.shape[1])[None, :]
            with np.errstate(invalid="ignore"):
                sb = np.where((db < limits[:, :1] - 1) | (db > limits[:, 1:] + 1), -np.inf, sb)
        jb = np.argmax(sb, axis=1)
        lr = np.abs((lc0 + jb + k) - xr - d)
        texture = np.sqrt(np.maximum(var_t, 0.0))
        with np.errstate(invalid="ignore"):
            unique = np.where(np.isfinite(second), best - second, 1.0)
        ok = (inside & inner & (best >= self.min_score) & (lr <= self.lr_tol) & (texture >= self.min_texture)
              & (unique >= self.min_uniqueness) & (d >= self.d_lo) & (d <= self.d_hi))
        if limits is not None:
            with np.errstate(invalid="ignore"):
                ok &= ~(d < limits[:, 0] - 0.5) & ~(d > limits[:, 1] + 0.5)
        with np.errstate(invalid="ignore"):
            distinct = np.clip(unique / np.maximum(1.0 - np.where(np.isfinite(second), second, 0.0), 1e-6), 0, 1)
            conf = np.where(ok, np.clip((best - self.min_score) / (1.0 - self.min_score), 0, 1) * (0.5 + 0.5 * distinct), 0.0)
        return d, np.where(np.isfinite(best), best, np.nan), lr, conf, ok

    def _refine(self, band, tmpl, w, pos):
        """Lucas-Kanade along the rows with gain and bias.

        ``S(x) = band(x + pos)`` over the template's columns, resampled by
        Keys' cubic convolution (a = -0.5; linear interpolation biases the
        shift towards whole pixels); the model ``tmpl = alpha S + beta`` is
        linearised in ``pos``.  Returns the refined positions (T,).
        """
        n = self.n
        T, _, Wb = band.shape
        sw = w.reshape(T, -1).astype(np.float64)
        tv = tmpl.reshape(T, -1).astype(np.float64)
        pos = pos.astype(np.float64).copy()
        finite = np.isfinite(pos)
        pos[~finite] = 0.0
        active = finite.copy()  # tips still moving
        span = np.arange(-2, n + 3)[None, None, :]  # the cubic taps of the columns -1..n (gradient margin)
        rows = np.arange(n)[None, :, None]
        ar = np.arange(T)[:, None, None]
        ones = np.ones((T, n * n), np.float64)
        for _ in range(self.lk_iter):
            i0 = np.floor(pos).astype(int)
            a = (pos - i0)[:, None, None]
            win = band[ar, rows, np.clip(i0[:, None, None] + span, 0, Wb - 1)]  # (T, n, n + 5)
            m = n + 2
            S3 = _cubic_shift(win, a, m, axis=2)
            S = S3[:, :, 1:n + 1].reshape(T, -1)
            G = 0.5 * (S3[:, :, 2:] - S3[:, :, :n]).reshape(T, -1)  # dS/dpos
            # weighted least squares of tmpl ~ a S + b + c G  (c = a * delta)
            A = np.stack([S, ones, G], axis=1)  # (T, 3, P)
            Aw = A * sw[:, None, :]
            M = Aw @ np.swapaxes(A, 1, 2) + 1e-9 * np.eye(3)
            rhs = (Aw @ tv[:, :, None])[..., 0]
            sol = np.linalg.solve(M, rhs[..., None])[..., 0]
            gain, c = sol[:, 0], sol[:, 2]
            with np.errstate(invalid="ignore", divide="ignore"):
                delta = np.where(gain > 1e-3, c / gain, 0.0)
            delta = np.clip(np.nan_to_num(delta), -1.0, 1.0)
            pos = np.clip(pos + np.where(active, delta, 0.0), 1.0, Wb - n - 2.0)
            # each tip stops on its own small step: a batch-wide test moved a converged tip on until the
            # slowest tip of the batch converged, so its disparity depended on the tips measured beside it
            active &= np.abs(delta) >= 1e-3
            if not np.any(active):
                break
        pos[~finite] = np.nan
        return pos


def _cubic_shift(x, frac, k, axis):
    """Samples ``k`` of ``x`` along ``axis`` at ``frac`` (broadcast) past each of its first ``k`` points.

    Keys' cubic convolution over the 4 taps ``i-1 .. i+2``: ``x`` holds
    ``k + 3`` points along ``axis``, output point ``i`` lies between input
    points ``i + 1`` and ``i + 2``.
    """
    def taps(j):  # a view, not a copy
        index = [slice(None)] * x.ndim
        index[axis] = slice(j, j + k)
        return x[tuple(index)]

    return (_keys(frac + 1) * taps(0) + _keys(frac) * taps(1)
            + _keys(1 - frac) * taps(2) + _keys(2 - frac) * taps(3))


def _keys(t, a=-0.5):
    """Keys' cubic convolution kernel at distances t in [0, 2]."""
    t = np.abs(t)
    return np.where(t <= 1, ((a + 2) * t - (a + 3)) * t * t + 1, ((a * t - 5 * a) * t + 8 * a) * t - 4 * a)

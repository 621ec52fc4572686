"""The CNN fingertip detector: coarse to fine, with sub-pixel soft-argmax.

Stage 1 (``CoarseNet``) sees the whole image at a quarter of its resolution
(160×120 for 640×480; weights of the first design: an eighth): it says
whether a hand is there, gives each tip's visibility and a heatmap per tip
(one cell = 16 full-resolution pixels) whose soft-argmax is the coarse tip
position.

Stage 2 (``MidNet``, optional: used when the weights hold it) sees a grey
half-resolution crop (``MID_CROP`` pixels, twice that in the image) round
each coarse tip and moves it by the soft-argmax of the crop's own finger's
heatmap: enough context to tell where along the finger the tip lies.

Stage 3 (``FineNet``) sees a full-resolution colour crop (``CROP``×``CROP``
pixels) centred on each tip so far (``fine_passes`` times, re-centred each
time); it has one heatmap per finger at half the crop's resolution and the
channel of the crop's own finger gives, by soft-argmax, the tip to a fraction
of a pixel, plus a second visibility opinion.  A tip the last pass moved more
than ``recentre_px`` gets one more pass on a crop re-centred on it.
A tip whose stage-1 map has a second candidate within ``ambiguity_gap``
logits of its peak (:data:`AMBIGUITY_GAP` by default) is not reported: most
gross errors start there.

The per-tip confidence is the sigmoid of the mean of the two stages'
visibility logits; a frame whose hand probability is below one half reports
``hand = False`` and zero confidence.

Two fingers whose answers fall on one tip are settled last
(:meth:`CNNDetector._resolve_duplicates`): one moves to a tip of its own, or
neither is reported.  :meth:`CNNDetector.detect_right` runs stages 1 and 2
alone, for the pipeline's right-view check.
"""

from __future__ import annotations

import os
import pickle
import warnings

import cv2
import numpy as np
import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from .._arrays import is_real, is_whole, whole_number
from .common import DATA_DIR, N_TIPS, TRAINED_SIZE, Detections, as_batch

__all__ = ["CNNDetector", "CoarseNet", "MidNet", "FineNet", "split_state", "MID_CROP", "soft_argmax",
           "local_soft_argmax", "DOWN", "COARSE_DOWN", "COARSE_CELL", "CROP", "DEFAULT_WEIGHTS", "coarse_to_full", "full_to_coarse"]

DOWN = 8  # the image shrunk by this factor: the LLM's level 0 and the first coarse nets' input
COARSE_DOWN = 4  # stage-1 input of the current coarse net: the image shrunk by this factor
COARSE_CELL = 16  # a stage-1 heatmap cell, full-resolution pixels
MID_CROP = 48  # stage-2 crop side in half-resolution grey pixels (96 full-resolution pixels)
CROP = 64  # stage-3 crop side in full-resolution pixels (the tip cap and some of its finger)
DEFAULT_WEIGHTS = os.path.join(DATA_DIR, "detector_cnn.pt")
COARSE_RADIUS = 2  # stage-1 soft-argmax window (cells) around the maximum; None: the whole map
FINE_PASSES = 1  # stage-3 passes over every tip, each re-centred on the last answer
#: after the passes, a tip its last pass moved farther than this (full-resolution pixels) from where its crop
#: was cut gets one more pass, re-centred: the fine stage leans towards its crop's centre (None: never).
#: Chosen on 400 validation renders (``heldout_set(400, seed=101)``): 95th percentile 2.57 px with one pass,
#: 2.45 px with this re-pass (11.6 % of the tips re-passed), 2.32 px with a second pass for every tip (about a
#: fifth more time); 1.0 px: 2.38 px but a tip sent 110 px off
RECENTRE_PX = 2.0
DUPLICATE_PX = 6.0  # two fingers' answers closer than this (full-resolution pixels) claim one tip
EXCLUDE_CELLS = 2.0  # radius (stage-1 cells) round the claimed tips where a relocated finger may not look
RETURN_PX = 6.0  # a relocated finger whose mid and fine stages bring it back this close claims the tip
#: views whose width differs from :data:`TRAINED_SIZE`'s by more than this fraction are detected resized to it
RESCALE_TOL = 0.1
#: a tip whose stage-1 map holds a second candidate (more than ``RUNNER_UP_CELLS`` cells from its peak) within
#: this many logits of the peak is not reported (see :meth:`CNNDetector._withhold_ambiguous`); None: all reported.
#: Chosen on validation renders (``tools/detector_thresholds.py``: 2000 frames of seed 102), the smallest
#: threshold of the sweep at which the one-sided 95 % bootstrap upper bounds of their mean and 95th percentile
#: meet the issue's mean <= 1.0 px and p95 <= 2.5 px (held-out sets scatter round the validation figure by about
#: 0.07 px in the mean): it withholds 4.5 % of the reported visible tips, gross errors (> 10 px) 73 -> 33, mean
#: 1.20 -> 0.93 px (bound 0.98), p95 2.62 -> 2.32 px (bound 2.41), misses 1.3 -> 5.7 %.  2.0, the first choice
#: (the point figures alone meet the targets), withholds 2.1 %: 0.98 px (bound 1.06) / 2.41 px (bound 2.51)
AMBIGUITY_GAP = 3.0
RUNNER_UP_CELLS = 3


def peak_gap(logits, radius=RUNNER_UP_CELLS):
    """How far each map's peak stands above its runner-up: (N, C, H, W) -> (N, C) logits.

    The runner-up is the largest logit more than ``radius`` cells (Euclidean)
    from the map's maximum: a second place where the tip could be.  A map
    with no cell that far gives ``inf``.  (numpy: a third of torch's time on
    these small maps, 0.09 ms for one frame's five.)
    """
    a = np.asarray(logits, dtype=np.float32)
    if a.ndim != 4 or a.shape[2] * a.shape[3] == 0:
        raise ValueError(f"logits must be maps (N, C, H, W) of at least one cell, got shape {a.shape}")
    # a negative radius was squared into a positive one, NaN made every map unambiguous (inf)
    if not (is_real(radius) and float(radius) >= 0):
        raise ValueError(f"radius must be a number >= 0 (cells), got {radius!r}")
    n, c, h, w = a.shape
    a = a.reshape(n, c, h * w)
    am = a.argmax(-1)
    gy, gx = np.divmod(np.arange(h * w), w)
    d2 = (gy - (am // w)[..., None]) ** 2 + (gx - (am % w)[..., None]) ** 2
    runner = np.where(d2 > radius ** 2, a, -np.inf).max(-1)
    return np.take_along_axis(a, am[..., None], -1)[..., 0] - runner


def _cbr(cin, cout, k=3, s=1, d=1):
    return nn.Sequential(nn.Conv2d(cin, cout, k, s, padding=d * (k // 2), dilation=d, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


def soft_argmax(logits):
    """Expected (x, y) under ``softmax`` over each map of ``logits`` (N, C, H, W).

    Returns (N, C, 2) in cell units (cell centres at integers, x along W).
    """
    n, c, h, w = logits.shape
    p = torch.softmax(logits.reshape(n, c, h * w), dim=-1).reshape(n, c, h, w)
    xs = torch.arange(w, dtype=logits.dtype, device=logits.device)
    ys = torch.arange(h, dtype=logits.dtype, device=logits.device)
    x = (p.sum(2) * xs).sum(-1)
    y = (p.sum(3) * ys).sum(-1)
    return torch.stack([x, y], dim=-1)


def local_soft_argmax(logits, radius):
    """Soft-argmax within a ``(2·radius+1)²`` window around each map's maximum: (N, C, H, W) -> (N, C, 2).

    Where a map has two modes (two candidate tips) the global expectation
    falls between them; the local one stays on the stronger mode.
    """
    n, c, h, w = logits.shape
    flat = logits.reshape(n, c, h * w)
    am = flat.argmax(-1)
    iy, ix = am // w, am % w
    off = torch.arange(-radius, radius + 1)
    ys = iy[..., None] + off  # (n, c, k)
    xs = ix[..., None] + off
    valid = ((ys >= 0) & (ys < h))[..., :, None] & ((xs >= 0) & (xs < w))[..., None, :]
    yc, xc = ys.clamp(0, h - 1), xs.clamp(0, w - 1)
    ni = torch.arange(n)[:, None, None, None]
    ci = torch.arange(c)[None, :, None, None]
    win = logits[ni, ci, yc[..., :, None], xc[..., None, :]]
    win = win.masked_fill(~valid, float("-inf"))
    k = win.shape[-1]
    p = torch.softmax(win.reshape(n, c, k * k), -1).reshape(n, c, k, k)
    x = (p.sum(-2) * xs.to(p.dtype)).sum(-1)
    y = (p.sum(-1) * ys.to(p.dtype)).sum(-1)
    return torch.stack([x, y], dim=-1)


class _Backbone(nn.Module):
    """Three stride-2 levels with dilated context and a top-down merge to 1/4.

    ``c = (c1, c2, c3, c4)``: channels at 1/2 (stem and, when ``c2``, one more
    3×3 block), at 1/4 and at 1/8 (two dilated blocks for context).
    """

    def __init__(self, c, in_channels=3):
        super().__init__()
        c1, c2, c3, c4 = c
        self.stem = _cbr(in_channels, c1, s=2)  # 1/2
        self.b1 = _cbr(c1, c2) if c2 else nn.Identity()
        self.d2 = _cbr(c2 or c1, c3, s=2)  # 1/4
        self.b2 = _cbr(c3, c3)
        self.d3 = _cbr(c3, c4, s=2)  # 1/8
        self.b3 = _cbr(c4, c4, d=2)
        self.b4 = _cbr(c4, c4, d=4)
        self.lat = nn.Conv2d(c4, c3, 1)
        self.merge = _cbr(c3, c3)
        self.half_channels = c2 or c1
        self.out_channels = c3
        self.pool_channels = 2 * c4

    normalise = True  # inputs are 0..255 pixel values (False: features of a layer before)

    def forward(self, x):
        if self.normalise:
            x = (x - 128.0) * (1.0 / 64.0)
        f1 = self.b1(self.stem(x))
        f2 = self.b2(self.d2(f1))
        f3 = self.b4(self.b3(self.d3(f2)))
        up = nn.functional.interpolate(self.lat(f3), size=f2.shape[-2:], mode="nearest")
        m = self.merge(f2 + up)
        pooled = torch.cat([f3.mean((2, 3)), f3.amax((2, 3))], dim=1)
        return f1, m, pooled


class _TipNet(nn.Module):
    """Image -> five tip heatmaps at 1/2 of the input resolution and pooled classification logits."""

    stride = 2  # heatmap cell in input pixels

    def __init__(self, channels, n_cls, in_channels=3):
        super().__init__()
        self.body = _Backbone(channels, in_channels)
        c1 = self.body.half_channels
        self.up = _cbr(self.body.out_channels, c1, k=1)
        self.skip = nn.Conv2d(c1, c1, 1)
        self.head = nn.Conv2d(c1, N_TIPS, 3, padding=1)
        self.cls = nn.Linear(self.body.pool_channels, n_cls)

    def forward(self, x):
        f1, m, pooled = self.body(x)
        up = nn.functional.interpolate(self.up(m), size=f1.shape[-2:], mode="bilinear", align_corners=False)
        h = self.head(torch.relu(up + self.skip(f1)))
        return h, self.cls(pooled)


class CoarseNet(_TipNet):
    """Whole image at 1/``down`` -> heatmaps (5, H/16, W/16 of the full image) and logits: visibility (5), hand (1).

    ``down`` 4 (the default) puts a learned stride-2 layer in front of the
    backbone, so that it sees the fingers' edges at 1/4 instead of an
    area-averaged 1/8 image (where a finger is two pixels wide and the fingers
    are easily confused); ``down`` 8 is the first, cheaper design.
    """

    def __init__(self, down=COARSE_DOWN):
        if down not in (4, 8):
            raise ValueError(f"down must be 4 or 8, got {down!r}")
        super().__init__((16, 16, 32, 48), N_TIPS + 1, in_channels=3 if down == 8 else 16)
        self.down = down
        self.stride = COARSE_CELL // down  # heatmap cell in input pixels
        self.pre = None
        if down == 4:
            self.pre = _cbr(3, 16, s=2)
            self.body.normalise = False

    def forward(self, x):
        if self.pre is not None:
            x = self.pre((x - 128.0) * (1.0 / 64.0))
        return super().forward(x)


class MidNet(_TipNet):
    """A grey half-resolution ``MID_CROP`` crop -> heatmaps (5, MID_CROP/2, MID_CROP/2) and visibility logits."""

    def __init__(self):
        super().__init__((16, 16, 32, 48), N_TIPS, in_channels=1)


class FineNet(_TipNet):
    """A full-resolution ``CROP`` crop -> heatmaps (5, CROP/2, CROP/2) and visibility logits (5)."""

    def __init__(self):
        super().__init__((16, 16, 32, 48), N_TIPS)


def coarse_to_full(cell_xy):
    """Heatmap-cell coordinates of the coarse net -> full-resolution pixels."""
    s = COARSE_CELL
    return cell_xy * s + (s - 1) / 2.0


def full_to_coarse(xy):
    s = COARSE_CELL
    return (xy - (s - 1) / 2.0) / s


def half_grey(images):
    """(B, H, W, 3) uint8 RGB -> (B, H/2, W/2) uint8 grey, area-averaged (the mid stage's input)."""
    b, h, w, _ = images.shape
    out = np.empty((b, h // 2, w // 2), np.uint8)
    for i in range(b):
        out[i] = cv2.resize(cv2.cvtColor(images[i], cv2.COLOR_RGB2GRAY), (w // 2, h // 2),
                            interpolation=cv2.INTER_AREA)
    return out


def fine_to_crop(cell_xy):
    """Fine-net heatmap cells -> pixels of the crop."""
    s = FineNet.stride
    return cell_xy * s + (s - 1) / 2.0


def crop_to_fine(xy):
    s = FineNet.stride
    return (xy - (s - 1) / 2.0) / s


def crop_origins(xy, width, height, size=CROP):
    """Integer top-left corners of ``size`` crops centred on ``xy`` (..., 2), kept inside the image."""
    o = np.rint(np.asarray(xy, dtype=np.float64) - size / 2.0).astype(np.int64)
    o[..., 0] = np.clip(o[..., 0], 0, max(0, width - size))
    o[..., 1] = np.clip(o[..., 1], 0, max(0, height - size))
    return o


def shrink(images, down=DOWN):
    """(B, H, W, 3) uint8 -> (B, H/down, W/down, 3) uint8 by area averaging.

    A power-of-two ``down`` whose steps divide the image runs as halvings
    (OpenCV's fast 2×2 path: 640×480 -> 160×120 in about 0.12 ms instead of
    0.5 ms in one step); the result differs from one step by at most one grey
    level, from rounding in between.
    """
    b, h, w, _ = images.shape
    size = (max(1, w // down), max(1, h // down))
    # a power of two that divides the image: that many halvings (0: one resize)
    halvings = int(down).bit_length() - 1 if down & (down - 1) == 0 and w % down == 0 and h % down == 0 else 0
    out = np.empty((b, size[1], size[0], 3), np.uint8)
    for i in range(b):
        img = images[i]
        if halvings:
            for _ in range(halvings):
                img = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
            out[i] = img
        else:
            out[i] = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    return out


STAGES = {"coarse": CoarseNet, "mid": MidNet, "fine": FineNet}


def _first_line(e):
    """The first line of an exception's message (torch's run to many)."""
    text = str(e).strip()
    return text.splitlines()[0] if text else "no detail"


def split_state(state):
    """A saved state dict (``stage.param`` keys) -> {stage: net with its weights} for the stages present."""
    if not isinstance(state, dict):
        raise TypeError(f"the file holds a {type(state).__name__}, not a state dict")
    nets = {}
    for name, cls in STAGES.items():
        sub = {k[len(name) + 1:]: v for k, v in state.items() if k.startswith(name + ".")}
        if sub:
            if name == "coarse":  # the design follows from the weights: a learned pre-stem or not
                nets[name] = cls(down=4 if any(k.startswith("pre.") for k in sub) else 8)
            else:
                nets[name] = cls()
            nets[name].load_state_dict(sub)
    return nets


def _fuse(module):
    """Fold every Conv2d+BatchNorm2d pair of ``_cbr`` blocks (eval mode, in place)."""
    for name, child in module.named_children():
        if isinstance(child, nn.Sequential) and len(child) == 3 and isinstance(child[1], nn.BatchNorm2d):
            setattr(module, name, nn.Sequential(fuse_conv_bn_eval(child[0], child[1]), child[2]))
        else:
            _fuse(child)
    return module


def _to_tensor(batch_hwc):
    return torch.from_numpy(batch_hwc).permute(0, 3, 1, 2).float()


class _Traced:
    """A network run through ``torch.jit`` graphs traced per input size (the same arithmetic, less Python).

    Small maps at batch 1 spend as long in the modules' Python calls as in the
    convolutions; a frozen trace of each input size removes that (detection
    at batch 1: about 8.7 -> 7.0 ms per frame, the same answers).  TorchScript
    is deprecated in torch 2.x: where tracing fails the network runs as it is.
    Attributes of the network (``down``, ``stride``) stay readable.
    """

    def __init__(self, net):
        self.net = net
        self._graphs = {}

    def __getattr__(self, name):
        return getattr(self.__dict__["net"], name)

    def __call__(self, x):
        key = tuple(x.shape[1:])
        graph = self._graphs.get(key)
        if graph is None:
            try:
                with torch.inference_mode(), warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    graph = torch.jit.freeze(torch.jit.trace(self.net, x, check_trace=False))
            except Exception:  # noqa: BLE001 - any failure of the optional speed-up: run the module itself
                graph = self.net
            self._graphs[key] = graph
        return graph(x)


class CNNDetector:
    """Coarse-to-fine CNN fingertip detector (see the module docstring).

    Parameters
    ----------
    coarse, mid, fine : torch.nn.Module
        The three stages (:meth:`load` reads them from the trained weights);
        ``mid`` may be None (crops go straight to the fine stage).
    threads : int, optional
        torch threads for detection.  torch's thread count is one setting
        for the whole process: each :meth:`detect` sets it
        (``torch.set_num_threads``) and leaves it so.  None or 0: torch's own.
    coarse_radius, fine_passes, recentre_px, ambiguity_gap : optional
        As the module constants of the same names (upper case).
    """

    def __init__(self, coarse, mid, fine, threads=None, coarse_radius=COARSE_RADIUS, fine_passes=FINE_PASSES,
                 recentre_px=RECENTRE_PX, ambiguity_gap=AMBIGUITY_GAP):
        self.coarse = _fuse(coarse.eval())
        self.mid = None if mid is None else _fuse(mid.eval())
        self.fine = _fuse(fine.eval())
        # checked here: torch's errors at the first detect() named neither (arange's step sign, set_num_threads)
        self.coarse_radius = _optional_setting(coarse_radius, "coarse_radius", whole=True)
        threads = _optional_setting(threads, "threads", whole=True, note=" (0: torch's setting)")
        self.fine_passes = whole_number(fine_passes, "fine_passes")
        if self.fine_passes < 0:
            raise ValueError(f"fine_passes must be >= 0, got {fine_passes!r}")
        self.recentre_px = _optional_setting(recentre_px, "recentre_px")
        self.ambiguity_gap = _optional_setting(ambiguity_gap, "ambiguity_gap")
        for net in (self.coarse, self.mid, self.fine):
            if net is None:
                continue
            # NHWC convolutions: about a quarter faster on the CPU for these small maps, and the
            # (H, W, 3) images arrive in that layout anyway
            net.to(memory_format=torch.channels_last)
            for p in net.parameters():
                p.requires_grad_(False)
        self.coarse, self.fine = _Traced(self.coarse), _Traced(self.fine)
        self.mid = None if self.mid is None else _Traced(self.mid)
        self.threads = threads

    @classmethod
    def load(cls, path=None, threads=None, **options):
        """Load the weights written by ``tools/train_detector.py`` (default: the committed ones).

        ``threads`` and ``options``: as the constructor's.
        """
        path = DEFAULT_WEIGHTS if path is None else os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"no CNN detector weights at {path}: run tools/train_detector.py")
        try:  # another file was torch's unpickler or zip-reader error, a state of other shapes load_state_dict's
            state = torch.load(path, map_location="cpu", weights_only=True)
            nets = split_state(state)
        except Exception as e:  # noqa: BLE001 - any failure to read them means: not our weights
            # the unpickler's own message only points at torch.load's documentation
            detail = "not a PyTorch weights file" if isinstance(e, pickle.UnpicklingError) else _first_line(e)
            raise ValueError(f"{path}: not CNN detector weights written by tools/train_detector.py "
                             f"({type(e).__name__}: {detail})") from None
        if "coarse" not in nets or "fine" not in nets:
            raise ValueError(f"{path}: no coarse and fine stage weights")
        return cls(nets["coarse"], nets.get("mid"), nets["fine"], threads=threads, **options)

    def detect(self, images):
        """Fingertips in ``images`` ((H, W, 3) or (B, H, W, 3) uint8 RGB) -> :class:`Detections`.

        The nets learnt the hand at the scale of :data:`TRAINED_SIZE` views;
        views more than :data:`RESCALE_TOL` wider or narrower are resized to
        that width first (the same field of view assumed) and the tips mapped
        back to their pixels.
        """
        return self._scaled(images, self.fine_passes)

    def _scaled(self, images, fine_passes):
        """:meth:`_detect` at the trained scale (see :meth:`detect`)."""
        least = CROP if self.mid is None else 2 * MID_CROP
        imgs = as_batch(images, min_size=least)
        b, h, w, _ = imgs.shape
        s = w / TRAINED_SIZE[0]
        size = (TRAINED_SIZE[0], int(round(h / s)))
        if b == 0 or abs(s - 1.0) <= RESCALE_TOL or size[1] < least:  # (a strip too low to resize: as it is)
            return self._detect(imgs, fine_passes)
        # a hand twice the trained size in pixels was found 13-85 px off (1280x960 at twice the focal length)
        interp = cv2.INTER_AREA if s > 1 else cv2.INTER_LINEAR
        det = self._detect(np.stack([cv2.resize(im, size, interpolation=interp) for im in imgs]), fine_passes)
        # pixel centres at integers in both images: x_full + 0.5 = (x_small + 0.5) * w / w_small
        xy = (det.xy + 0.5) * np.array([w / size[0], h / size[1]]) - 0.5
        return Detections(xy=xy, confidence=det.confidence, hand=det.hand)

    @torch.inference_mode()
    def _detect(self, images, fine_passes):
        if self.threads:
            torch.set_num_threads(self.threads)
        # the crops of the mid (2 MID_CROP image pixels) and fine (CROP) stages must fit in the image
        imgs = as_batch(images, min_size=CROP if self.mid is None else 2 * MID_CROP)
        b, h, w, _ = imgs.shape
        if b == 0:
            return Detections(xy=np.zeros((0, N_TIPS, 2)), confidence=np.zeros((0, N_TIPS)), hand=np.zeros(0, bool))
        heat, cls = self.coarse(_to_tensor(shrink(imgs, self.coarse.down)))
        cell = soft_argmax(heat) if self.coarse_radius is None else local_soft_argmax(heat, self.coarse_radius)
        xy = coarse_to_full(cell).numpy().astype(np.float64)  # (B, 5, 2)
        hand = torch.sigmoid(cls[:, N_TIPS]).numpy() >= 0.5
        vis_coarse = cls[:, :N_TIPS].numpy()
        conf = np.zeros((b, N_TIPS))
        idx = np.flatnonzero(hand)
        if len(idx) and self.mid is not None:
            xy[idx] = self._mid(imgs[idx], xy[idx])
        if len(idx):
            logit = vis_coarse[idx]
            for _ in range(fine_passes):
                start = xy[idx]
                fxy, fvis = self._refine(imgs, idx, start, w, h)
                xy[idx] = fxy
            if fine_passes or self.ambiguity_gap is not None:  # the stage-1 maps of the frames with a hand
                heat_seen = heat[torch.as_tensor(idx)].numpy()
            if fine_passes:  # fxy: the last pass's answers, settled in place before they go back into xy
                if self.recentre_px is not None:
                    self._recentre(imgs, idx, start, fxy)
                logit = 0.5 * (logit + fvis)  # the fine stage's visibility opinion counts as much as the coarse one's
                self._resolve_duplicates(imgs[idx], heat_seen, fxy, logit, vis_coarse[idx])
                xy[idx] = fxy
            if self.ambiguity_gap is not None:
                logit = self._withhold_ambiguous(heat_seen, logit)
            conf[idx] = 1.0 / (1.0 + np.exp(-logit))
        return Detections(xy=xy, confidence=conf, hand=hand)

    def _recentre(self, imgs, idx, start, xy):
        """One more stage-3 pass for the tips the last pass moved far (in place on ``xy``).

        ``start`` (n, 5, 2) is where the last pass cut its crops, ``xy`` its
        answers.  A tip that moved more than :attr:`recentre_px` sat that far
        off its crop's centre, where the fine stage is least precise.  A crop
        that re-centring would not move (at the image border) is not cut
        again.  The new pass moves the tip only: the visibility opinion stays
        the last full pass's (taking the new pass's reported 114 instead of
        101 of the 200 hidden tips of the validation renders, at no gain in
        pixel error).
        """
        h, w = imgs.shape[1:3]
        far = np.linalg.norm(xy - start, axis=-1) > self.recentre_px
        far &= np.any(crop_origins(xy, w, h) != crop_origins(start, w, h), axis=-1)
        j, k = np.nonzero(far)
        if not len(j):
            return
        xy[j, k] = self._refine_one(imgs, idx[j], xy[j, k], k)[0]

    def _withhold_ambiguous(self, heat, logit):
        """Visibility logits (n, 5) with the tips of ambiguous stage-1 maps set to -inf (not reported).

        Most gross errors (an answer on another finger or another part of the
        hand) come from a stage-1 map with two candidate places of nearly the
        same strength, where stage 1 picked the wrong one and the finer
        stages, seeing only its crop, refined it faithfully.  A tip whose map
        has a runner-up (:func:`peak_gap`) within :attr:`ambiguity_gap` logits
        of its peak is not reported: a missing tip costs the pipeline less
        than a wrong one.
        """
        ambiguous = peak_gap(heat) < self.ambiguity_gap
        return np.where(ambiguous, -np.inf, logit)

    def detect_right(self, images):
        """Quick detections for the pipeline's right-view check: the coarse and mid stages only.

        About half of :meth:`detect`'s time; a few pixels less precise.
        """
        return self._scaled(images, 0)

    def _resolve_duplicates(self, imgs, heat, xy, logit, vis_coarse):
        """Two fingers on one tip: move the one with another tip to go to, or report neither (in place).

        The commonest gross error of the detector is a finger's answer on a
        neighbouring finger's tip, which that finger found too.  For such a
        pair each finger is sent to the strongest cell of its own stage-1 map
        away from the claimed tips and refined by the mid and fine stages:
        the finger that comes back to the claimed tip owns it (those stages
        see the finger, not just the tip); the other keeps its new place.
        If both come back, or neither, which one is wrong is unknown and
        neither is reported (logit -inf): a missing tip costs the pipeline
        less than a wrong one.
        """
        h, w = imgs.shape[1:3]
        gap = np.linalg.norm(xy[:, :, None] - xy[:, None, :], axis=-1)  # (n, 5, 5)
        close = np.argwhere(np.triu(gap < DUPLICATE_PX, 1))
        if not len(close):
            return
        # each frame's pairs in turn (a pair settled first may part the next one), all frames' turns batched
        queues = {}
        for i, k, j in close:
            queues.setdefault(int(i), []).append((int(k), int(j)))
        gy, gx = np.mgrid[0:heat.shape[2], 0:heat.shape[3]]
        while queues:
            turn = []
            for i in list(queues):
                q = queues[i]
                while q and not np.hypot(*(xy[i, q[0][0]] - xy[i, q[0][1]])) < DUPLICATE_PX:
                    q.pop(0)  # an earlier pair of this frame moved one of them
                if q:
                    turn.append((i, *q.pop(0)))
                if not q:
                    del queues[i]
            if not turn:
                break
            rows, starts, fingers, spots = [], [], [], []
            for i, k, j in turn:
                spot = 0.5 * (xy[i, k] + xy[i, j])
                taken = full_to_coarse(np.vstack([spot, xy[i, [f for f in range(N_TIPS) if f not in (k, j)]]]))
                for f in (k, j):
                    m = heat[i, f].copy()
                    for c in taken:
                        m[(gx - c[0]) ** 2 + (gy - c[1]) ** 2 <= EXCLUDE_CELLS ** 2] = -np.inf
                    cy, cx = np.unravel_index(np.argmax(m), m.shape)
                    starts.append(coarse_to_full(np.array([cx, cy], float)))
                    rows.append(i)
                    fingers.append(f)
                spots.append(spot)
            rows, starts, fingers = np.array(rows), np.array(starts), np.array(fingers)
            if self.mid is not None:
                starts = self._mid_one(imgs, rows, starts, fingers)
            fxy, fvis = self._refine_one(imgs, rows, starts, fingers)
            for n, (i, k, j) in enumerate(turn):
                moved = {}
                for m_, f in enumerate((k, j)):
                    r = 2 * n + m_
                    moved[f] = (fxy[r], fvis[r], np.hypot(*(fxy[r] - spots[n])) < RETURN_PX)
                back = [f for f in (k, j) if moved[f][2]]
                if len(back) == 1:
                    f = j if back[0] == k else k
                    xy[i, f] = moved[f][0]
                    logit[i, f] = 0.5 * (vis_coarse[i, f] + moved[f][1])
                else:
                    logit[i, [k, j]] = -np.inf

    def _mid(self, imgs, xy):
        """Stage 2 on grey half-resolution crops around ``xy`` (n, 5, 2) of ``imgs`` (n, H, W, 3)."""
        n, h, w = imgs.shape[:3]
        c = (xy - 0.5) / 2.0  # full -> half-resolution pixels
        orig = crop_origins(c, w // 2, h // 2, MID_CROP)
        crops = _half_grey_crops(imgs, orig, MID_CROP)
        mh, _ = self.mid(torch.from_numpy(crops.reshape(-1, 1, MID_CROP, MID_CROP)).float())
        return _own_tips(mh, orig) * 2.0 + 0.5

    def _mid_one(self, imgs, rows, xy, fingers):
        """Stage 2 for single fingers: tip ``xy`` (n, 2) of finger ``fingers`` (n,) in image ``rows`` (n,)."""
        h, w = imgs.shape[1:3]
        orig = crop_origins((xy - 0.5) / 2.0, w // 2, h // 2, MID_CROP)[:, None]
        crops = _half_grey_crops(imgs[rows], orig, MID_CROP)
        mh, _ = self.mid(torch.from_numpy(crops.reshape(-1, 1, MID_CROP, MID_CROP)).float())
        own = mh[torch.arange(len(rows)), torch.as_tensor(fingers)][:, None]
        return (fine_to_crop(soft_argmax(own)[:, 0]).numpy().astype(np.float64) + orig[:, 0]) * 2.0 + 0.5

    def _refine_one(self, imgs, rows, xy, fingers):
        """Stage 3 for single fingers, as :meth:`_mid_one`: new xy (n, 2) and visibility logits (n,)."""
        h, w = imgs.shape[1:3]
        orig = crop_origins(xy, w, h)[:, None]
        crops = _cut_crops(imgs, rows, orig, CROP)
        fh, fcls = self.fine(_to_tensor(crops.reshape(-1, CROP, CROP, 3)))
        f = torch.as_tensor(fingers)
        own = fh[torch.arange(len(rows)), f][:, None]
        return fine_to_crop(soft_argmax(own)[:, 0]).numpy().astype(np.float64) + orig[:, 0], \
            fcls[torch.arange(len(rows)), f].numpy()

    def _refine(self, imgs, idx, xy, w, h):
        """One stage-3 pass on crops centred on ``xy`` (n, 5, 2) of images ``idx``: new xy, visibility logits."""
        orig = crop_origins(xy, w, h)  # (n, 5, 2)
        crops = _cut_crops(imgs, idx, orig, CROP)
        fh, fcls = self.fine(_to_tensor(crops.reshape(-1, CROP, CROP, 3)))
        fvis = torch.diagonal(fcls.reshape(len(idx), N_TIPS, N_TIPS), dim1=1, dim2=2).numpy()
        return _own_tips(fh, orig), fvis


def _optional_setting(v, name, whole=False, note=""):
    """A detector setting that may be None, else a number >= 0: None, int (``whole``) or float; ValueError naming it."""
    if v is None:
        return None
    ok = is_whole(v) if whole else is_real(v)
    if not (ok and float(v) >= 0):  # NaN fails here too
        raise ValueError(f"{name} must be None or {'a whole number' if whole else 'a number'} >= 0{note}, got {v!r}")
    return int(v) if whole else float(v)


def _cut_crops(images, rows, orig, size):
    """Square crops ``size`` at ``orig`` (n, m, 2) of ``images[rows]`` -> (n, m, size, size[, C]) uint8.

    ``rows`` picks the images without copying the whole batch.
    """
    crops = np.empty((len(rows), orig.shape[1], size, size) + images.shape[3:], np.uint8)
    for j, i in enumerate(rows):
        for k in range(orig.shape[1]):
            x0, y0 = orig[j, k]
            crops[j, k] = images[i, y0:y0 + size, x0:x0 + size]
    return crops


def _half_grey_crops(images, orig, size):
    """Crops of :func:`half_grey` ``images`` (n, H, W, 3) at half-resolution ``orig`` (n, m, 2) -> (n, m, size, size).

    The same pixels as cutting the crops from ``half_grey(images)``, for a
    fraction of the work: only each crop's full-resolution square (at even
    coordinates, so the 2x2 area blocks are the same) is converted and halved.
    """
    crops = np.empty((len(images), orig.shape[1], size, size), np.uint8)
    full = 2 * size
    for j in range(len(images)):
        for k in range(orig.shape[1]):
            x0, y0 = 2 * orig[j, k]
            patch = cv2.cvtColor(np.ascontiguousarray(images[j, y0:y0 + full, x0:x0 + full]), cv2.COLOR_RGB2GRAY)
            crops[j, k] = cv2.resize(patch, (size, size), interpolation=cv2.INTER_AREA)
    return crops


def _own_tips(heat, orig):
    """Heatmaps (n·5, 5, h, w) of the crops at ``orig`` (n, 5, 2) -> each crop's own finger's tip (n, 5, 2).

    Crop ``(j, k)`` was cut round finger ``k``: its channel ``k`` holds that
    finger's tip; the answer is in the pixels the crops were cut from.
    """
    n = orig.shape[0]
    heat = heat.reshape(n, N_TIPS, N_TIPS, *heat.shape[-2:])
    own = torch.diagonal(heat, dim1=1, dim2=2).permute(0, 3, 1, 2)  # (n, 5, h, w)
    return fine_to_crop(soft_argmax(own)).numpy().astype(np.float64) + orig

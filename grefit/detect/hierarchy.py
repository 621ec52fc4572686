"""The paper's fingertip detector: Gabor jets + Local Linear Map nets, coarse to fine.

Level 0 sees the whole image in grey at 1/8 resolution (80×60 for 640×480),
encoded as Gabor jets on a grid and reduced by PCA; one LLM net maps that to
the five tip positions, their visibility and whether a hand is there at all.

Levels 1 and 2 refine each tip separately: a grey crop centred on the
previous estimate (level 1: half resolution, ``L1_CROP`` pixels; level 2: full
resolution, ``L2_CROP`` pixels) is encoded the same way and a per-finger LLM
net maps it to the displacement from the crop centre to the tip (and, at
level 2, to the tip's visibility).

Training (:func:`train_llm_detector`) runs on the same rendered data as the
CNN; each level learns on crops displaced by errors drawn like those of the
level before it, measured on held-out images.
"""

from __future__ import annotations

import os
import time
import zipfile

import cv2
import numpy as np

from .common import DATA_DIR, N_TIPS, TRAINED_SIZE, Detections, as_batch
from .gabor import GaborBank, PCA
from .llm import LocalLinearMap

__all__ = ["LLMDetector", "train_llm_detector", "DEFAULT_LLM_WEIGHTS"]

DEFAULT_LLM_WEIGHTS = os.path.join(DATA_DIR, "detector_llm.npz")
FORMAT = "grefit-llm-detector-1"
L0_DOWN = 8
L1_CROP = 40  # half-resolution pixels (80 full-resolution pixels)
L2_CROP = 24  # full-resolution pixels
COORD_SCALE = 100.0  # level-0 coordinates are learnt as (xy - centre) / COORD_SCALE


def _banks():
    return (GaborBank((4.0, 8.0), 4, (10, 8)),  # level 0 on 80×60
            GaborBank((3.0, 6.0), 4, (8, 8)),  # level 1 on 40×40 half-res crops
            GaborBank((3.0, 6.0), 4, (6, 6)))  # level 2 on 24×24 full-res crops


def _grey(rgb):
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def _crop_grey(img, centre, size):
    """``size`` crop around ``centre`` kept inside ``img``; returns crop and integer origin."""
    h, w = img.shape[:2]
    x0 = int(np.clip(np.rint(centre[0] - size / 2.0), 0, max(0, w - size)))
    y0 = int(np.clip(np.rint(centre[1] - size / 2.0), 0, max(0, h - size)))
    return img[y0:y0 + size, x0:x0 + size], np.array([x0, y0], np.float64)


class LLMDetector:
    """Gabor + LLM coarse-to-fine fingertip detector (see the module docstring)."""

    def __init__(self, pcas, nets0, nets1, nets2):
        self.banks = _banks()
        self.pcas = pcas  # three PCA, one per level
        self.net0 = nets0  # one LLM: features -> 10 coords, 5 vis, 1 hand
        self.nets1 = nets1  # five LLMs: features -> (dx, dy) full-res px
        self.nets2 = nets2  # five LLMs: features -> (dx, dy, vis)

    # ------------------------------------------------------------------ I/O
    @classmethod
    def load(cls, path=None):
        """Load the weights written by ``tools/train_detector.py`` (default: the committed ones)."""
        path = DEFAULT_LLM_WEIGHTS if path is None else os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"no LLM detector weights at {path}: run tools/train_detector.py")
        try:  # another file was numpy's pickle refusal, a zip error or a KeyError for a missing array
            try:
                z = np.load(path, allow_pickle=False)
            except ValueError:  # numpy's advice to load it unpickled (allow_pickle=) misled: it is no archive at all
                raise ValueError(f"{path}: not a {FORMAT} file (not an .npz archive)") from None
            if not hasattr(z, "files"):  # a .npy file: one array, no archive
                raise ValueError(f"{path}: not a {FORMAT} file (a single array, not an .npz archive)")
            with z:
                fmt = str(z["format"]) if "format" in z.files else None
                if fmt != FORMAT:
                    raise ValueError(f"{path}: not a {FORMAT} file (LLM detector weights of tools/train_detector.py)")
                pcas = [PCA.from_arrays(z, f"p{i}_") for i in range(3)]
                net0 = LocalLinearMap.from_arrays(z, "l0_")
                nets1 = [LocalLinearMap.from_arrays(z, f"l1_{k}_") for k in range(N_TIPS)]
                nets2 = [LocalLinearMap.from_arrays(z, f"l2_{k}_") for k in range(N_TIPS)]
        except ValueError as e:
            if str(e).startswith(f"{path}: "):
                raise
            raise ValueError(f"{path}: not a {FORMAT} file ({e})") from None
        except (OSError, KeyError, EOFError, zipfile.BadZipFile) as e:
            raise ValueError(f"{path}: not a {FORMAT} file ({type(e).__name__}: {e})") from None
        return cls(pcas, net0, nets1, nets2)

    def save(self, path):
        arrays = {"format": np.array(FORMAT)}
        for i, p in enumerate(self.pcas):
            arrays.update(p.to_arrays(f"p{i}_"))
        arrays.update(self.net0.to_arrays("l0_"))
        for k in range(N_TIPS):
            arrays.update(self.nets1[k].to_arrays(f"l1_{k}_"))
            arrays.update(self.nets2[k].to_arrays(f"l2_{k}_"))
        np.savez_compressed(path, **arrays)

    # ------------------------------------------------------------------ levels
    def level0_features(self, grey_small):
        """Level-0 jets of a grey 1/8 image."""
        return self.banks[0].jets(grey_small)

    def level0(self, feats, width, height):
        """Level 0 on jets of the whole view: tips (B, 5, 2) in pixels of a ``width`` x ``height`` view,
        visibility (B, 5) and hand (B,) scores.  The offsets were learnt in pixels of
        :data:`TRAINED_SIZE` views and are scaled to this view's."""
        out = self.net0.predict(self.pcas[0].transform(feats))
        centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
        scale = COORD_SCALE * np.array([width / TRAINED_SIZE[0], height / TRAINED_SIZE[1]])
        xy = out[:, :10].reshape(-1, N_TIPS, 2) * scale + centre
        return xy, out[:, 10:15], out[:, 15]

    def refine(self, level, greys, xy):
        """One refinement level for all tips of all images: greys (B, H, W), xy (B, 5, 2) -> new xy, aux."""
        b = len(greys)
        new = xy.copy()
        aux = np.zeros((b, N_TIPS))
        bank = self.banks[level]
        pca = self.pcas[level]
        nets = self.nets1 if level == 1 else self.nets2
        for k in range(N_TIPS):
            feats, origins = [], []
            for i in range(b):
                if level == 1:
                    c = (xy[i, k] - 0.5) / 2.0
                    crop, o = _crop_grey(greys[i], c, L1_CROP)
                    centre_full = (o + L1_CROP / 2.0 - 0.5) * 2.0 + 0.5
                else:
                    crop, o = _crop_grey(greys[i], xy[i, k], L2_CROP)
                    centre_full = o + L2_CROP / 2.0 - 0.5
                feats.append(bank.jets(crop))
                origins.append(centre_full)
            out = nets[k].predict(pca.transform(np.stack(feats)))
            new[:, k] = np.stack(origins) + out[:, :2]
            if out.shape[1] > 2:
                aux[:, k] = out[:, 2]
        return new, aux

    def detect(self, images):
        """Fingertips in ``images`` ((H, W, 3) or (B, H, W, 3) uint8 RGB) -> :class:`Detections`."""
        imgs = as_batch(images, min_size=2 * L1_CROP)  # the level-1 crops fit in the image
        b, h, w, _ = imgs.shape
        if b == 0:
            return Detections(xy=np.zeros((0, N_TIPS, 2)), confidence=np.zeros((0, N_TIPS)), hand=np.zeros(0, bool))
        greys = np.stack([_grey(im) for im in imgs])
        half = np.stack([cv2.resize(g, (w // 2, h // 2), interpolation=cv2.INTER_AREA) for g in greys])
        # the level-0 image the nets learnt (80x60 for 640x480), whatever the view's size: same Gabor scales
        l0 = (TRAINED_SIZE[0] // L0_DOWN, TRAINED_SIZE[1] // L0_DOWN)
        small = [cv2.resize(g, l0, interpolation=cv2.INTER_AREA) for g in greys]
        feats = np.stack([self.level0_features(s) for s in small])
        xy, vis0, hand_score = self.level0(feats, w, h)
        hand = hand_score >= 0.5
        conf = np.zeros((b, N_TIPS))
        idx = np.flatnonzero(hand)
        if len(idx):
            xy1, _ = self.refine(1, half[idx], xy[idx])
            xy2, vis2 = self.refine(2, greys[idx], xy1)
            xy[idx] = xy2
            conf[idx] = np.clip(0.5 * (vis0[idx] + vis2), 0.0, 1.0)
        return Detections(xy=xy, confidence=conf, hand=hand)


# ---------------------------------------------------------------------- training
def _inside(tips, w, h):
    return (tips[..., 0] > -0.5) & (tips[..., 0] < w - 0.5) & (tips[..., 1] > -0.5) & (tips[..., 1] < h - 0.5)


def _resample_offsets(rng, n, err_pool, limit):
    if err_pool is None or len(err_pool) == 0:
        off = rng.normal(0, limit / 4.0, (n, 2))
    else:
        off = err_pool[rng.integers(len(err_pool), size=n)] * rng.uniform(0.8, 1.3, (n, 1))
    return np.clip(off, -limit, limit)


def _level_samples(ds, level, pairs, offsets, bank):
    """Jets of crops displaced by ``offsets`` from the true tip; targets = displacement crop centre -> tip."""
    tips = np.asarray(ds["tips"])
    feats = np.zeros((len(pairs), bank.n_features), np.float32)
    targets = np.zeros((len(pairs), 2))
    for j, (i, k) in enumerate(pairs):
        t = tips[i, k].astype(np.float64)
        if level == 1:
            store, org = ds["half"][i, k], ds["half_org"][i, k].astype(np.float64)
            c = (t + offsets[j] - 0.5) / 2.0 - org  # in stored half-res crop pixels
            crop, o = _crop_grey(store, c, L1_CROP)
            centre_full = ((org + o) + L1_CROP / 2.0 - 0.5) * 2.0 + 0.5
        else:
            store, org = ds["crops"][i, k], ds["crop_org"][i, k].astype(np.float64)
            c = t + offsets[j] - org
            crop, o = _crop_grey(_grey(np.ascontiguousarray(store)), c, L2_CROP)
            centre_full = org + o + L2_CROP / 2.0 - 0.5
        feats[j] = bank.jets(crop)
        targets[j] = t - centre_full
    return feats, targets


def train_llm_detector(ds, train_idx, val_idx, seed=0, nodes=(160, 48, 48), dims=(48, 32, 24),
                       epochs=(3, 6), log=None):
    """Train the three levels on the cached dataset ``ds``; returns (LLMDetector, report dict)."""
    rng = np.random.default_rng(seed + 11)
    say = log or (lambda s: None)
    banks = _banks()
    w, h = ds["meta"]["image_size"]
    tips = np.asarray(ds["tips"], np.float64)
    vis = np.asarray(ds["visible"], bool)
    hand = np.asarray(ds["hand"], bool)
    inside = _inside(tips, w, h) & hand[:, None]
    t0 = time.time()
    # -- level 0: whole image
    def feats0(idx):
        out = np.zeros((len(idx), banks[0].n_features), np.float32)
        for j, i in enumerate(idx):
            g = _grey(np.ascontiguousarray(ds["small"][i]))
            out[j] = banks[0].jets(cv2.resize(g, (w // L0_DOWN, h // L0_DOWN), interpolation=cv2.INTER_AREA))
        return out

    f_tr, f_va = feats0(train_idx), feats0(val_idx)
    pca0 = PCA(dims[0]).fit(f_tr)
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])

    def targets0(idx):
        t = np.concatenate([((tips[idx] - centre) / COORD_SCALE).reshape(len(idx), -1),
                            vis[idx].astype(float), hand[idx, None].astype(float)], 1)
        m = np.concatenate([np.repeat(inside[idx], 2, axis=1).astype(float),
                            np.repeat(hand[idx, None], N_TIPS, 1).astype(float), np.ones((len(idx), 1))], 1)
        return np.where(m > 0, t, 0.0), m

    t_tr, m_tr = targets0(train_idx)
    net0 = LocalLinearMap(nodes[0], seed=seed)
    net0.fit(pca0.transform(f_tr), t_tr, mask=m_tr, epochs_w=epochs[0], epochs_lms=epochs[1])
    det = LLMDetector([pca0, None, None], net0, None, None)
    xy0, _, hs = det.level0(f_va, w, h)
    e0 = (xy0 - tips[val_idx])[vis[val_idx]]
    report = {"level0_val_px": float(np.linalg.norm(e0, axis=1).mean()) if len(e0) else None,
              "hand_val_acc": float(((hs >= 0.5) == hand[val_idx]).mean())}
    say(f"llm level 0: val mean {report['level0_val_px']:.2f} px, hand acc {report['hand_val_acc']:.3f} "
        f"({time.time() - t0:.0f} s)")
    # -- levels 1, 2: per-finger refinement, trained behind the previous level's errors
    err_pool = e0
    limits = {1: L1_CROP - 4.0, 2: L2_CROP / 2.0 - 2.0}
    for level in (1, 2):
        bank = banks[level]
        data = {}
        for k in range(N_TIPS):
            pairs_tr = np.array([(i, k) for i in train_idx if inside[i, k]], dtype=np.int64).reshape(-1, 2)
            pairs_va = np.array([(i, k) for i in val_idx if vis[i, k]], dtype=np.int64).reshape(-1, 2)
            off_tr = _resample_offsets(rng, len(pairs_tr), err_pool, limits[level])
            off_va = _resample_offsets(rng, len(pairs_va), err_pool, limits[level])
            data[k] = (pairs_tr, _level_samples(ds, level, pairs_tr, off_tr, bank),
                       pairs_va, _level_samples(ds, level, pairs_va, off_va, bank))
        pca = PCA(dims[level]).fit(np.concatenate([data[k][1][0] for k in range(N_TIPS)]))
        nets, errs = [], []
        for k in range(N_TIPS):
            pairs_tr, (ft, tt), pairs_va, (fv, tv) = data[k]
            if level == 2:
                tt = np.concatenate([tt, vis[pairs_tr[:, 0], pairs_tr[:, 1]][:, None].astype(float)], 1)
                m = np.ones_like(tt)
                m[:, :2] = vis[pairs_tr[:, 0], pairs_tr[:, 1]][:, None]  # coordinates only where the tip shows
            else:
                m = np.ones_like(tt)
            net = LocalLinearMap(nodes[level], seed=seed + 100 * level + k)
            net.fit(pca.transform(ft), tt, mask=m, epochs_w=epochs[0], epochs_lms=epochs[1])
            nets.append(net)
            if len(fv):
                errs.append(net.predict(pca.transform(fv))[:, :2] - tv)
        e = np.concatenate(errs) if errs else np.zeros((0, 2))
        report[f"level{level}_val_px"] = float(np.linalg.norm(e, axis=1).mean()) if len(e) else None
        say(f"llm level {level}: val mean {report[f'level{level}_val_px']:.2f} px ({time.time() - t0:.0f} s)")
        det.pcas[level] = pca
        if level == 1:
            det.nets1 = nets
        else:
            det.nets2 = nets
        err_pool = e
    report["seconds"] = time.time() - t0
    return det, report

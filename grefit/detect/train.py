"""Training of the two CNN stages on a rendered dataset (see :mod:`grefit.detect.data`).

Both stages learn sub-pixel coordinates through soft-argmax: the loss is the
L1 distance of the soft-argmax point to the true tip plus a cross-entropy of
the heatmap against a small Gaussian around the tip (it keeps the
distribution peaked, so the expectation is not pulled to the map's centre),
and binary cross-entropies for visibility (and, in stage 1, the hand).

Stage 2 trains on crops whose centre is the true tip displaced by a random
error drawn like stage 1's errors on held-out validation images: the
refinement sees at training what it will see behind stage 1.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from .cnn import (COARSE_DOWN, CROP, MID_CROP, CoarseNet, FineNet, MidNet, coarse_to_full, crop_to_fine, fine_to_crop,
                  full_to_coarse, soft_argmax)
from .data import BIG, HALF_BIG

COARSE_LR = 3e-3  # peak learning rates (AdamW, warm-up then cosine decay)
CROP_LR = 3e-3

__all__ = ["train_coarse", "train_fine", "coarse_errors", "fine_errors", "heatmap_loss", "jitter_crops", "LEVELS",
           "CropLevel"]

class CropLevel(NamedTuple):
    """A crop stage's data: where its crops are stored and how it cuts them."""

    store: str  # dataset array of the stored crops round each true tip
    origin: str  # dataset array of those crops' origins in the (scaled) image
    scale: float  # one pixel of the level in full-resolution pixels
    size: int  # side of the crop the net sees
    stored: int  # side of the stored crop
    net: type  # the stage's network class


LEVELS = {
    "mid": CropLevel("half", "half_org", 2.0, MID_CROP, HALF_BIG, MidNet),
    "fine": CropLevel("crops", "crop_org", 1.0, CROP, BIG, FineNet),
}

OCCLUDED_WEIGHT = 0.3  # coordinate-loss weight of a tip hidden behind the hand (stage 1)


def heatmap_loss(logits, target_xy, weight, sigma=0.8):
    """Soft-argmax L1 + Gaussian cross-entropy, weighted per map.

    logits (N, C, H, W); target_xy (N, C, 2) in cell units; weight (N, C).
    Returns (loss, soft-argmax xy (N, C, 2)).
    """
    n, c, h, w = logits.shape
    xy = soft_argmax(logits)
    l1 = (xy - target_xy).abs().sum(-1)
    xs = torch.arange(w, dtype=logits.dtype)
    ys = torch.arange(h, dtype=logits.dtype)
    gx = torch.exp(-((xs[None, None, :] - target_xy[..., :1]) ** 2) / (2 * sigma ** 2))  # (N, C, W)
    gy = torch.exp(-((ys[None, None, :] - target_xy[..., 1:]) ** 2) / (2 * sigma ** 2))  # (N, C, H)
    g = gy[..., :, None] * gx[..., None, :]
    g = g / g.sum((-2, -1), keepdim=True).clamp_min(1e-12)
    logp = torch.log_softmax(logits.reshape(n, c, -1), -1).reshape(n, c, h, w)
    ce = -(g * logp).sum((-2, -1))
    denom = weight.sum().clamp_min(1.0)
    return ((l1 + 0.1 * ce) * weight).sum() / denom, xy


def _augment(x, gen):
    """Colour, brightness, contrast and noise jitter on a float (N, 3, H, W) batch in [0, 255]."""
    n = x.shape[0]
    gain = 1.0 + 0.25 * (torch.rand(n, 1, 1, 1, generator=gen) * 2 - 1)
    tint = 1.0 + 0.08 * (torch.rand(n, x.shape[1], 1, 1, generator=gen) * 2 - 1)
    bias = 25.0 * (torch.rand(n, 1, 1, 1, generator=gen) * 2 - 1)
    mean = x.mean((1, 2, 3), keepdim=True)
    x = (x - mean) * gain * tint + mean + bias
    sigma = 4.0 * torch.rand(n, 1, 1, 1, generator=gen)
    x = x + sigma * torch.randn(x.shape, generator=gen)
    return x.clamp(0.0, 255.0)


def _schedule(opt, step, total, lr, warm=100):
    warm = max(1, min(warm, total // 10))
    f = min(1.0, (step + 1) / warm) * 0.5 * (1 + math.cos(math.pi * min(1.0, step / max(1, total))))
    for g in opt.param_groups:
        g["lr"] = lr * max(f, 0.02)


def _coarse_targets(ds, idx):
    tips = np.asarray(ds["tips"][idx], np.float32)
    vis = np.asarray(ds["visible"][idx], bool)
    hand = np.asarray(ds["hand"][idx], bool)
    w, h = ds["meta"]["image_size"]
    inside = (tips[..., 0] > -0.5) & (tips[..., 0] < w - 0.5) & (tips[..., 1] > -0.5) & (tips[..., 1] < h - 0.5)
    inside &= hand[:, None]
    wgt = np.where(vis, 1.0, np.where(inside, OCCLUDED_WEIGHT, 0.0)).astype(np.float32)
    return (torch.from_numpy(full_to_coarse(tips)), torch.from_numpy(wgt),
            torch.from_numpy(vis.astype(np.float32)), torch.from_numpy(hand.astype(np.float32)))


def _run_epochs(net, epochs, steps_per_epoch, lr, max_steps, batch_loss, log, name):
    """AdamW with warm-up and cosine decay; ``batch_loss(epoch, j)`` gives each step's loss."""
    net.train()
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    total = epochs * steps_per_epoch if max_steps is None else min(max_steps, epochs * steps_per_epoch)
    history, step, t0 = [], 0, time.time()
    for ep in range(epochs):
        losses = []
        for j in range(steps_per_epoch):
            if step >= total:
                break
            _schedule(opt, step, total, lr)
            loss = batch_loss(ep, j)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.item())
            step += 1
        if losses:
            history.append(float(np.mean(losses)))
            if log is not None:
                log(f"{name} epoch {ep + 1}/{epochs}: loss {history[-1]:.4f} ({time.time() - t0:.0f} s)")
        if step >= total:
            break
    net.eval()
    return net, history


def _epoch_order(rng, items):
    """``order(ep)``: a fresh permutation of ``items`` per epoch, drawn when the epoch starts."""
    cache = {}

    def order(ep):
        if ep not in cache:
            cache.clear()
            cache[ep] = items[rng.permutation(len(items))]
        return cache[ep]

    return order


def _own_torch_rng(fn):
    """Run ``fn`` on a fork of torch's global RNG: its seeded draws stay the same, the caller's state is kept.

    (``torch.manual_seed`` inside the trainers reset the caller's global torch RNG.)
    """
    import functools

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with torch.random.fork_rng(devices=[]):
            return fn(*args, **kwargs)

    return wrapped


@_own_torch_rng
def train_coarse(ds, train_idx, epochs=10, batch=32, lr=COARSE_LR, seed=0, log=None, max_steps=None, net=None):
    """Train stage 1 on the shrunk images ``train_idx`` (``ds["quarter"]``, or ``ds["small"]`` for a 1/8 net).

    Returns (net, list of per-epoch mean losses).
    """
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    order = _epoch_order(np.random.default_rng(seed), np.asarray(train_idx))
    net = CoarseNet() if net is None else net
    bce = nn.BCEWithLogitsLoss()
    small = ds["quarter"] if net.down == COARSE_DOWN else ds["small"]

    def batch_loss(ep, j):
        idx = np.sort(order(ep)[j * batch:(j + 1) * batch])
        x = _augment(torch.from_numpy(np.asarray(small[idx])).permute(0, 3, 1, 2).float(), gen)
        txy, wgt, vis, hand = _coarse_targets(ds, idx)
        heat, cls = net(x)
        loss_xy, _ = heatmap_loss(heat, txy, wgt)
        # visibility is only asked where there is a hand
        vis_loss = (nn.functional.binary_cross_entropy_with_logits(cls[:, :5], vis, reduction="none")
                    * hand[:, None]).sum() / hand.sum().clamp_min(1.0) / 5.0
        return loss_xy + 0.5 * vis_loss + 0.5 * bce(cls[:, 5], hand)

    return _run_epochs(net, epochs, max(1, len(train_idx) // batch), lr, max_steps, batch_loss, log, "coarse")


@torch.inference_mode()
def coarse_errors(net, ds, idx, batch=64):
    """Stage-1 full-resolution tip positions minus truth, for ``idx`` -> ((n, 5, 2) errors, (n, 5) visible)."""
    net.eval()
    small = ds["quarter"] if net.down == COARSE_DOWN else ds["small"]
    out = []
    for j in range(0, len(idx), batch):
        b = idx[j:j + batch]
        x = torch.from_numpy(np.asarray(small[b])).permute(0, 3, 1, 2).float()
        heat, _ = net(x)
        out.append(coarse_to_full(soft_argmax(heat)).numpy() - np.asarray(ds["tips"][b]))
    err = np.concatenate(out) if out else np.zeros((0, 5, 2))
    return err, np.asarray(ds["visible"][idx], bool)


def jitter_crops(ds, pairs, offsets, level="fine"):
    """Crops of a level (``LEVELS``) from the stored tip crops for (image, tip) ``pairs`` (n, 2).

    The crop is centred on the true tip plus ``offsets`` (n, 2) full-resolution
    pixels, kept inside the stored crop (itself inside the image, as at
    detection time).  Returns (crops (n, size, size[, 3]) uint8, tip position
    in the crop (n, 2) in the level's pixels).
    """
    lv = LEVELS[level]
    size = lv.size
    i, k = pairs[:, 0], pairs[:, 1]
    tips = (np.asarray(ds["tips"])[i, k].astype(np.float64) - (lv.scale - 1) / 2.0) / lv.scale
    org = np.asarray(ds[lv.origin])[i, k].astype(np.float64)
    centre = tips + np.asarray(offsets) / lv.scale - org  # in stored-crop pixels
    o = np.clip(np.rint(centre - size / 2.0), 0, lv.stored - size).astype(np.int64)
    ar = np.arange(size)
    ys = (o[:, 1][:, None] + ar)[:, :, None]
    xs = (o[:, 0][:, None] + ar)[:, None, :]
    crops = ds[lv.store][i[:, None, None], k[:, None, None], ys, xs]
    return crops, tips - org - o


def _as_input(crops):
    x = torch.from_numpy(np.ascontiguousarray(crops)).float()
    return x[:, None] if x.ndim == 3 else x.permute(0, 3, 1, 2)


def _offset_limit(level):
    lv = LEVELS[level]
    return lv.scale * (lv.size / 2.0 - 4.0)


def _draw_offsets(rng, n, err_pool):
    """Stage-1-like displacements: resampled validation errors, with a little extra spread."""
    if err_pool is None or len(err_pool) == 0:
        return rng.normal(0, 3.0, (n, 2))
    e = err_pool[rng.integers(len(err_pool), size=n)]
    return e * rng.uniform(0.7, 1.5, (n, 1)) + rng.normal(0, 1.0, (n, 2))


def _tip_pairs(ds, images, need_visible=False):
    """(image, tip) pairs of ``images`` whose tip is in the image (and visible, when asked)."""
    w, h = ds["meta"]["image_size"]
    tips = np.asarray(ds["tips"])
    ok = (tips[..., 0] > -0.5) & (tips[..., 0] < w - 0.5) & (tips[..., 1] > -0.5) & (tips[..., 1] < h - 0.5)
    ok &= np.asarray(ds["hand"], bool)[:, None]
    if need_visible:
        ok &= np.asarray(ds["visible"], bool)
    return np.array([(i, k) for i in images for k in range(5) if ok[i, k]], dtype=np.int64).reshape(-1, 2)


def _own_maps(heat, k):
    """The heatmap of each crop's own finger: heat (n, 5, h, w), k (n,) -> (n, 1, h, w)."""
    return heat[torch.arange(len(k)), torch.as_tensor(k)][:, None]


@_own_torch_rng
def train_fine(ds, train_idx, err_pool=None, epochs=6, batch=128, lr=CROP_LR, seed=0, log=None, max_steps=None,
               net=None, level="fine"):
    """Train a crop stage (``level`` "mid" or "fine") on jittered tip crops of the images ``train_idx``.

    ``err_pool`` (m, 2): the previous stage's errors in full-resolution pixels
    to draw the crop displacements from.  Returns (net, per-epoch losses).
    """
    store = LEVELS[level].store
    limit = _offset_limit(level)
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed + 1)
    rng = np.random.default_rng(seed + 1)
    net = LEVELS[level].net() if net is None else net
    # materialise the arrays that crops are cut from (memory-mapped on disk otherwise)
    ds = dict(ds)
    ds[store] = np.asarray(ds[store])
    vis_all = np.asarray(ds["visible"], bool)
    pairs = _tip_pairs(ds, train_idx)
    order = _epoch_order(rng, pairs)

    def batch_loss(ep, j):
        pb = order(ep)[j * batch:(j + 1) * batch]
        off = np.clip(_draw_offsets(rng, len(pb), err_pool), -limit, limit)
        crops, txy = jitter_crops(ds, pb, off, level)
        x = _augment(_as_input(crops), gen)
        vis = torch.from_numpy(vis_all[pb[:, 0], pb[:, 1]].astype(np.float32))
        heat, cls = net(x)
        tgt = torch.from_numpy(crop_to_fine(txy).astype(np.float32))[:, None]
        loss_xy, _ = heatmap_loss(_own_maps(heat, pb[:, 1]), tgt, vis[:, None], sigma=1.0)
        vis_loss = nn.functional.binary_cross_entropy_with_logits(cls[torch.arange(len(pb)), pb[:, 1]], vis)
        return loss_xy + 0.3 * vis_loss

    return _run_epochs(net, epochs, max(1, len(pairs) // batch), lr, max_steps, batch_loss, log, level)


def fine_errors(net, ds, idx, err_pool, seed=0, batch=256, level="fine"):
    """A crop stage's errors (full-resolution pixels, (n, 2)) on visible tips of images ``idx``.

    The crops are displaced like the previous stage's errors (``err_pool``).
    """
    rng = np.random.default_rng(seed + 7)
    scale = LEVELS[level].scale
    limit = _offset_limit(level)
    pairs = _tip_pairs(ds, idx, need_visible=True)
    errs = []
    net.eval()
    with torch.inference_mode():
        for j in range(0, len(pairs), batch):
            pb = pairs[j:j + batch]
            off = np.clip(_draw_offsets(rng, len(pb), err_pool), -limit, limit)
            crops, txy = jitter_crops(ds, pb, off, level)
            heat, _ = net(_as_input(crops))
            xy = fine_to_crop(soft_argmax(_own_maps(heat, pb[:, 1]))[:, 0].numpy())
            errs.append((xy - txy) * scale)
    return np.concatenate(errs) if errs else np.zeros((0, 2))

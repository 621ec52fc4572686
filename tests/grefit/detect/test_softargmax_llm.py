"""Soft-argmax sub-pixel accuracy, the Local Linear Map net, Gabor/PCA encoding."""

import numpy as np
import pytest
import torch

from grefit.detect.cnn import coarse_to_full, crop_origins, full_to_coarse, shrink, soft_argmax
from grefit.detect.gabor import PCA, GaborBank
from grefit.detect.llm import LocalLinearMap


def gaussian_logits(centres, h, w, sigma):
    ys, xs = np.mgrid[0:h, 0:w]
    maps = [-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * sigma ** 2) for cx, cy in centres]
    return torch.tensor(np.stack(maps)[None], dtype=torch.float64)


@pytest.mark.parametrize("sigma", [0.7, 1.0, 1.5])
def test_soft_argmax_recovers_subpixel_gaussian_centres(sigma):
    rng = np.random.default_rng(0)
    centres = rng.uniform(6, 14, size=(5, 2))  # away from the borders of a 20x20 map
    xy = soft_argmax(gaussian_logits(centres, 20, 20, sigma))[0].numpy()
    assert np.abs(xy - centres).max() < 1e-3


def test_soft_argmax_shape_and_axes():
    logits = torch.full((2, 5, 6, 9), -50.0)
    logits[0, 3, 4, 7] = 50.0  # row 4, column 7
    xy = soft_argmax(logits)
    assert xy.shape == (2, 5, 2)
    assert torch.allclose(xy[0, 3], torch.tensor([7.0, 4.0]), atol=1e-6)


def test_coarse_cell_mapping_roundtrip_and_crop_origins():
    xy = np.array([[10.3, 470.2], [639.0, 0.0]])
    assert np.allclose(coarse_to_full(full_to_coarse(xy)), xy)
    o = crop_origins(xy, 640, 480, size=40)
    assert o.min() >= 0 and (o[:, 0] <= 600).all() and (o[:, 1] <= 440).all()


def piecewise_linear(x):
    return np.stack([np.abs(x[:, 0]) + 2 * np.maximum(x[:, 1], 0), x[:, 0] - np.abs(x[:, 1])], 1)


def test_llm_learns_piecewise_linear_function():
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (1500, 2))
    net = LocalLinearMap(24, seed=2)
    hist = net.fit(x, piecewise_linear(x), epochs_w=3, epochs_lms=5)
    assert hist[-1] < 1e-2
    xt = rng.uniform(-1, 1, (400, 2))
    err = np.abs(net.predict(xt) - piecewise_linear(xt))
    # exact inside cells that do not straddle a kink; small on average
    assert np.median(err) < 1e-3
    assert err.mean() < 0.03
    # a constant-output map (no B) would be far worse
    y_only = net.y[net.winners(xt)]
    assert np.abs(y_only - piecewise_linear(xt)).mean() > 3 * err.mean()


def test_llm_winner_take_all_output_rule_and_io():
    net = LocalLinearMap(2)
    net.w = np.array([[0.0, 0.0], [10.0, 0.0]])
    net.y = np.array([[1.0], [5.0]])
    net.B = np.array([[[2.0, 0.0]], [[0.0, 3.0]]])
    x = np.array([[1.0, 1.0], [9.0, 2.0]])
    assert np.allclose(net.predict(x), [[1.0 + 2.0], [5.0 + 6.0]])
    back = LocalLinearMap.from_arrays(net.to_arrays("n_"), "n_")
    assert np.allclose(back.predict(x), net.predict(x))


def test_llm_mask_ignores_unknown_targets():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (600, 1))
    t = np.concatenate([2 * x, np.where(x > 0, 1e3, 0.0)], 1)
    mask = np.ones_like(t)
    mask[:, 1] = x[:, 0] <= 0  # the second output is unknown (garbage) for x > 0
    net = LocalLinearMap(6, seed=0)
    net.fit(x, t, mask=mask, epochs_w=2, epochs_lms=4)
    p = net.predict(x)
    assert np.abs(p[:, 0] - 2 * x[:, 0]).max() < 0.05
    assert np.abs(p[x[:, 0] < -0.3, 1]).max() < 1.0


def test_gabor_jets_and_pca():
    bank = GaborBank((4.0, 8.0), 4, (5, 4))
    img = np.zeros((40, 50), np.uint8)
    img[:, 25:] = 200  # a vertical edge
    f = bank.jets(img)
    assert f.shape == (bank.n_features,) and np.isfinite(f).all()
    # orientation 0 (filters varying along x) answers a vertical edge more than orientation 90°
    n_cells = 20
    mags = f[n_cells:].reshape(len(bank.kernels), n_cells)
    assert mags[0].sum() > 5 * mags[2].sum()
    assert np.allclose(bank.jets(img + 0), f)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 6)) @ np.diag([5, 3, 1, 0.1, 0.1, 0.1])
    p = PCA(3).fit(x)
    z = p.transform(x)
    assert z.shape == (200, 3) and abs(z[:, 0].std(ddof=1) - 1) < 1e-6
    back = PCA.from_arrays(p.to_arrays("p_"), "p_")
    assert np.allclose(back.transform(x), z, atol=1e-4)


def test_local_soft_argmax_stays_on_the_stronger_mode():
    from grefit.detect.cnn import local_soft_argmax

    two = gaussian_logits([(4.3, 5.6), (15.0, 12.0)], 20, 20, 1.0)
    two = torch.logsumexp(torch.stack([two[:, :1], two[:, 1:] - 0.5]), 0)  # second mode weaker
    g = soft_argmax(two)[0, 0].numpy()
    loc = local_soft_argmax(two, 3)[0, 0].numpy()
    assert np.linalg.norm(g - [4.3, 5.6]) > 3.0  # the global expectation lies between the modes
    assert np.linalg.norm(loc - [4.3, 5.6]) < 0.05
    edge = gaussian_logits([(0.2, 19.0)], 20, 20, 0.7)
    assert np.isfinite(local_soft_argmax(edge, 2).numpy()).all()


def test_shrink_matches_one_area_resize_within_one_grey_level():
    import cv2

    rng = np.random.default_rng(3)
    imgs = rng.integers(0, 256, (2, 96, 128, 3), dtype=np.uint8)
    imgs[1] = cv2.GaussianBlur(imgs[1], (0, 0), 3.0)
    for down in (2, 4, 8):
        got = shrink(imgs, down)
        assert got.shape == (2, 96 // down, 128 // down, 3)
        for i in range(2):
            ref = cv2.resize(imgs[i], (128 // down, 96 // down), interpolation=cv2.INTER_AREA)
            assert np.abs(got[i].astype(int) - ref).max() <= 1
    # block means by hand: a 4x4 block of constant value shrinks to that value exactly
    flat = np.kron(rng.integers(0, 256, (1, 6, 8, 3)), np.ones((1, 4, 4, 1))).astype(np.uint8)
    np.testing.assert_array_equal(shrink(flat, 4)[0], flat[0, ::4, ::4])
    # a size the halvings do not divide takes one area resize, as OpenCV does it
    odd = imgs[:, :90, :126]
    np.testing.assert_array_equal(shrink(odd, 4)[0],
                                  cv2.resize(odd[0], (31, 22), interpolation=cv2.INTER_AREA))


def test_gabor_jets_are_the_same_bits_every_call():
    # cv2.magnitude (IPP) rounded differently by the alignment of its buffers, which numpy's allocator picks
    # anew each call: the same crop gave jets 1 ulp apart, so two runs of tools/train_detector.py (and of the
    # LLM detector) differed, the level-1 PCA of a small training set by whole components
    bank = GaborBank((3.0, 6.0), 4, (8, 8))
    rng = np.random.default_rng(3)
    for _ in range(6):
        img = rng.integers(0, 256, (40, 40)).astype(np.uint8)
        ref = bank.jets(img)
        spacers = []  # held blocks of the filter outputs' size: the next allocations land at other alignments
        for j in range(24):
            spacers.append(np.empty(img.size * 4 + 16 * j, np.uint8))
            assert np.array_equal(bank.jets(img), ref)

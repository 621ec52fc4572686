"""A tiny training on a few rendered images: the losses fall; the LLM hierarchy trains and loads."""

import numpy as np
import pytest
import torch

from grefit.detect import LLMDetector
from grefit.detect.data import load_dataset, render_dataset
from grefit.detect.hierarchy import train_llm_detector
from grefit.detect.train import jitter_crops, train_coarse, train_fine


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    torch.set_num_threads(2)
    root = tmp_path_factory.mktemp("renders")
    folder = render_dataset(16, seed=3, root=str(root), n_backgrounds=4)
    return load_dataset(folder)


def test_rendered_dataset_is_consistent(tiny):
    n = tiny["meta"]["n"]
    assert tiny["small"].shape == (n, 60, 80, 3)
    assert tiny["crops"].shape[:2] == (n, 5)
    vis = np.asarray(tiny["visible"])
    assert vis.any()
    # a stored crop contains its tip wherever the tip is in the image
    tips, org = np.asarray(tiny["tips"]), np.asarray(tiny["crop_org"])
    rel = tips - org
    size = tiny["crops"].shape[2]
    assert ((rel[vis] >= -0.5) & (rel[vis] <= size - 0.5)).all()


@pytest.mark.parametrize("level", ["mid", "fine"])
def test_jitter_crops_put_the_tip_where_they_say(tiny, level):
    from grefit.detect.train import LEVELS

    size = LEVELS[level].size
    vis = np.asarray(tiny["visible"])
    pairs = np.argwhere(vis)[:6]
    crops, txy = jitter_crops(tiny, pairs, np.zeros((len(pairs), 2)), level)
    assert crops.shape[:3] == (len(pairs), size, size)
    # centred crops: the tip sits in the middle unless the crop hit a border of the image
    assert (np.abs(txy - (size - 1) / 2.0) <= size / 2.0).all()
    # a displacement of the crop moves the tip the other way (where no border intervenes)
    crops2, txy2 = jitter_crops(tiny, pairs, np.full((len(pairs), 2), 4.0), level)
    scale = LEVELS[level].scale
    moved = np.abs(txy - txy2 - 4.0 / scale) < 0.51
    assert moved.mean() > 0.5


def test_coarse_loss_falls(tiny):
    idx = np.arange(12)
    _, hist = train_coarse(tiny, idx, epochs=20, batch=8, lr=3e-3, seed=0)
    assert len(hist) == 20
    assert np.mean(hist[-5:]) < 0.8 * np.mean(hist[:3])


@pytest.mark.parametrize("level", ["mid", "fine"])
def test_crop_stage_loss_falls(tiny, level):
    idx = np.arange(12)
    # crops displaced by up to 10 px: the untrained net's answer (the crop centre) is far off
    pool = np.random.default_rng(0).uniform(-10, 10, (200, 2)) * (2.0 if level == "mid" else 1.0)
    _, hist = train_fine(tiny, idx, err_pool=pool, epochs=40, batch=32, lr=3e-3, seed=0, max_steps=40, level=level)
    assert np.mean(hist[-5:]) < 0.85 * np.mean(hist[:3])


def test_llm_hierarchy_trains_saves_and_loads(tiny, tmp_path):
    det, report = train_llm_detector(tiny, np.arange(12), np.arange(12, 16), nodes=(4, 3, 3), dims=(6, 6, 6),
                                     epochs=(1, 2))
    assert report["level0_val_px"] is not None
    path = tmp_path / "llm.npz"
    det.save(path)
    back = LLMDetector.load(path)
    img = np.asarray(tiny["crops"][0, 0])  # any image will do for the shape contract
    a, b = det.detect(img), back.detect(img)
    assert np.allclose(a.xy, b.xy, atol=1e-3) and a.xy.shape == (1, 5, 2)


def test_right_view_scenes_carry_the_right_cameras_labels():
    from grefit.detect.data import BackgroundPool, SceneSampler, render_scene
    from grefit.render import Renderer
    from grefit.rig import default_rig

    rig = default_rig()
    renderer = Renderer(*rig.image_size)
    rng = np.random.default_rng(1)
    backgrounds = BackgroundPool(renderer, rig, 2, rng)
    sampler = SceneSampler(p_right=1.0, p_no_hand=0.0)
    # the same draws as render_scene makes, to know the posture and palm pose behind the labels
    state = np.random.default_rng(7)
    angles, pose, _, _ = sampler.scene(np.random.default_rng(7))
    img, px, vis, has_hand = render_scene(sampler, state, rig, renderer, backgrounds)
    assert has_hand and vis.any()
    tips_left = pose.apply(sampler.hand.fingertips(angles))
    np.testing.assert_allclose(px, rig.project(tips_left, "right"), atol=1e-9)
    assert np.all(rig.project(tips_left, "left")[:, 0] - px[:, 0] > 0)  # a positive disparity: not the left view
    out = renderer.render(angles, rig, view="right", palm_pose=pose)
    for u, v in np.rint(px[vis]).astype(int):  # visible tips lie on the hand in the right image
        assert out.ids[max(v - 2, 0):v + 3, max(u - 2, 0):u + 3].max() > 0
    with pytest.raises(ValueError, match="p_right"):
        SceneSampler(p_right=1.5)


def test_renders_through_a_given_rig_carry_its_labels(tmp_path):
    from grefit.rig import StereoRig, default_rig

    base = default_rig()
    wide = StereoRig(base.K1, base.D1, base.K2, base.D2, base.R, [-0.10, 0.0, 0.0], base.image_size)
    from grefit.detect.data import SceneSampler

    right = SceneSampler(p_right=1.0, p_no_hand=0.0)  # every scene through the right camera
    a = render_dataset(3, seed=4, root=str(tmp_path), n_backgrounds=2, sampler=right)
    b = render_dataset(3, seed=4, root=str(tmp_path), n_backgrounds=2, sampler=right, rig=wide)
    assert a != b  # the rig is part of the cache key
    # the same scenes seen from a camera 4 cm further right: every tip lies further left in the image,
    # by f * 0.04 m / depth (about 100 px at the palm's 0.37 m)
    ta, tb = np.asarray(load_dataset(a)["tips"]), np.asarray(load_dataset(b)["tips"])
    shift = ta[..., 0] - tb[..., 0]
    assert np.all(shift > 60) and np.all(shift < 200)
    np.testing.assert_allclose(ta[..., 1], tb[..., 1], atol=1e-6)


def test_the_samplers_settings_are_part_of_the_render_cache_key(tmp_path):
    from grefit.detect.data import SceneSampler

    # no scene has a hand with p_no_hand=1: a cache hit on the default sampler's renders would hold hands
    empty = render_dataset(2, seed=4, root=str(tmp_path), n_backgrounds=2, sampler=SceneSampler(p_no_hand=1.0))
    usual = render_dataset(2, seed=4, root=str(tmp_path), n_backgrounds=2, sampler=SceneSampler(p_no_hand=0.0))
    assert empty != usual
    assert not np.asarray(load_dataset(empty)["hand"]).any() and np.asarray(load_dataset(usual)["hand"]).all()
    assert render_dataset(2, seed=4, root=str(tmp_path), n_backgrounds=2, sampler=SceneSampler(p_no_hand=0.0)) == usual


def test_training_keeps_the_callers_torch_rng_and_its_own_seed(tiny):
    # torch.manual_seed inside the trainers reset the caller's global torch RNG
    import torch

    from psom.robots.finger_baselines import _mlp

    idx = np.arange(12)
    nets = []
    for outer in (1, 2):  # another global state before: the same seeded network after
        torch.manual_seed(outer)
        state = torch.get_rng_state()
        net, _ = train_coarse(tiny, idx, epochs=1, batch=8, seed=0, max_steps=2)
        assert torch.equal(torch.get_rng_state(), state)
        nets.append(net.state_dict())
    assert all(torch.equal(nets[0][k], nets[1][k]) for k in nets[0])
    state = torch.get_rng_state()
    a, b = _mlp((5,), 3), _mlp((5,), 3)
    assert torch.equal(torch.get_rng_state(), state)
    assert all(torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters()))

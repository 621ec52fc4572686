"""Kinematic hand: forward kinematics against hand-computed cases, limits, coupling."""

import json

import numpy as np
import pytest

from grefit.hand import FINGERS, JOINT_NAMES, SEGMENT_NAMES, HandModel, segment_index

L = 0.185  # metres, the default hand
H = HandModel()


def idx(name):
    return JOINT_NAMES.index(name)


def angles(**kw):
    a = np.zeros(20)
    for k, v in kw.items():
        a[idx(k)] = v
    return a


def middle_mcp():
    # the middle finger's metacarpal runs along +y from the wrist: MCP at (0, 0.446 L, 0)
    return np.array([0.0, 0.446 * L, 0.0])


def middle_lengths():
    return 0.266 * L, 0.170 * L, 0.108 * L


def test_names_and_shapes():
    assert len(JOINT_NAMES) == 20 and len(set(JOINT_NAMES)) == 20
    assert JOINT_NAMES[:4] == ("thumb_cmc_abd", "thumb_cmc_flex", "thumb_mcp_flex", "thumb_ip_flex")
    assert JOINT_NAMES[4:8] == ("index_mcp_abd", "index_mcp_flex", "index_pip_flex", "index_dip_flex")
    assert len(SEGMENT_NAMES) == 16 and SEGMENT_NAMES[0] == "palm"
    assert SEGMENT_NAMES[segment_index("ring", 2)] == "ring_distal"
    assert H.limits_deg.shape == (20, 2)
    assert H.forward(np.zeros(20)).shape == (1, 16, 4, 4)
    assert H.forward(np.zeros((7, 20))).shape == (7, 16, 4, 4)
    assert H.fingertips(np.zeros(20)).shape == (5, 3)
    assert H.fingertips(np.zeros((3, 20))).shape == (3, 5, 3)
    with pytest.raises(ValueError):
        H.fingertips(np.zeros(19))


def test_segment_lengths_follow_published_proportions():
    s = H.segment_lengths
    assert s["index"]["proximal"] == pytest.approx(0.245 * L)
    assert s["little"]["distal"] == pytest.approx(0.093 * L)
    assert s["thumb"]["metacarpal"] == pytest.approx(0.251 * L)
    big = HandModel(200.0)
    a = np.random.default_rng(0).uniform(H.limits_deg[:, 0], H.limits_deg[:, 1], (5, 20))
    np.testing.assert_allclose(big.fingertips(a), H.fingertips(a) * 200.0 / 185.0, atol=1e-12)


def test_flat_hand_middle_finger_points_along_y():
    tip = H.fingertips(np.zeros(20))[2]
    np.testing.assert_allclose(tip, [0.0, (0.446 + 0.266 + 0.170 + 0.108) * L, 0.0], atol=1e-12)


def test_mcp_flexion_90_points_the_finger_palmar():
    l1, l2, l3 = middle_lengths()
    tip = H.fingertips(angles(middle_mcp_flex=90))[2]
    np.testing.assert_allclose(tip, middle_mcp() + [0.0, 0.0, l1 + l2 + l3], atol=1e-12)


def test_mcp_and_pip_90_curl_the_finger_back():
    l1, l2, l3 = middle_lengths()
    tip = H.fingertips(angles(middle_mcp_flex=90, middle_pip_flex=90))[2]
    np.testing.assert_allclose(tip, middle_mcp() + [0.0, -(l2 + l3), l1], atol=1e-12)
    # and the DIP at 90 as well: the distal phalanx points back along +y from the DIP
    tip = H.fingertips(angles(middle_mcp_flex=90, middle_pip_flex=90, middle_dip_flex=90))[2]
    np.testing.assert_allclose(tip, middle_mcp() + [0.0, -l2, l1 - l3], atol=1e-12)


def test_general_planar_flexion_matches_closed_form():
    l1, l2, l3 = middle_lengths()
    t1, t2, t3 = np.radians([30.0, 45.0, 20.0])
    expect = middle_mcp() + np.array([
        0.0,
        l1 * np.cos(t1) + l2 * np.cos(t1 + t2) + l3 * np.cos(t1 + t2 + t3),
        l1 * np.sin(t1) + l2 * np.sin(t1 + t2) + l3 * np.sin(t1 + t2 + t3),
    ])
    got = H.finger_tip("middle", [0.0, 30.0, 45.0, 20.0])
    np.testing.assert_allclose(got, expect, atol=1e-12)


def test_abduction_turns_in_the_palm_plane():
    l = sum(middle_lengths())
    a = np.radians(10.0)
    tip = H.fingertips(angles(middle_mcp_abd=10))[2]  # middle finger: positive is radial (+x)
    np.testing.assert_allclose(tip, middle_mcp() + l * np.array([np.sin(a), np.cos(a), 0.0]), atol=1e-12)
    # abduction is away from the middle finger: index radial, ring and little ulnar
    flat = H.fingertips(np.zeros(20))
    assert H.fingertips(angles(index_mcp_abd=10))[1, 0] > flat[1, 0]
    assert H.fingertips(angles(ring_mcp_abd=10))[3, 0] < flat[3, 0]
    assert H.fingertips(angles(little_mcp_abd=10))[4, 0] < flat[4, 0]


def test_flexion_is_towards_the_palm_for_every_digit():
    flat = H.fingertips(np.zeros(20))
    for d, f in enumerate(FINGERS):
        for j in (1, 2, 3):
            bent = H.fingertips(angles(**{JOINT_NAMES[4 * d + j]: 30.0}))
            assert bent[d, 2] > flat[d, 2] + 1e-3, JOINT_NAMES[4 * d + j]
    # thumb palmar abduction lifts the thumb off the palm plane (+z)
    assert H.fingertips(angles(thumb_cmc_abd=40))[0, 2] > flat[0, 2] + 0.02


def test_frames_are_rigid_and_chain_consistently():
    rng = np.random.default_rng(1)
    a = rng.uniform(H.limits_deg[:, 0], H.limits_deg[:, 1], (20, 20))
    F = H.forward(a)
    R = F[..., :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    for d, f in enumerate(FINGERS):
        lengths = list(H.segment_lengths[f].values())[1:]
        s = segment_index(f, 0)
        for k in range(2):  # each joint sits at the previous segment's end
            end = F[:, s + k, :3, 3] + lengths[k] * F[:, s + k, :3, 1]
            np.testing.assert_allclose(F[:, s + k + 1, :3, 3], end, atol=1e-12)
        tip = F[:, s + 2, :3, 3] + lengths[2] * F[:, s + 2, :3, 1]
        np.testing.assert_allclose(H.fingertips(a)[:, d], tip, atol=1e-12)
        np.testing.assert_allclose(H.finger_tip(f, a[:, 4 * d:4 * d + 4]), tip, atol=1e-12)


def test_batched_equals_single():
    a = np.random.default_rng(2).uniform(H.limits_deg[:, 0], H.limits_deg[:, 1], (4, 20))
    batch = H.fingertips(a)
    for i in range(4):
        np.testing.assert_allclose(H.fingertips(a[i]), batch[i], atol=1e-15)


def test_limits_are_anatomical_and_clip_enforces_them():
    lim = dict(zip(JOINT_NAMES, map(tuple, H.limits_deg)))
    for f in FINGERS[1:]:
        assert lim[f"{f}_mcp_flex"] == (0.0, 90.0)
        assert lim[f"{f}_pip_flex"] == (0.0, 110.0)
        assert lim[f"{f}_dip_flex"] == (0.0, 90.0)
        assert lim[f"{f}_mcp_abd"] == (-15.0, 15.0)
    assert np.all(H.limits_deg[:, 0] <= 0) and np.all(H.limits_deg[:, 1] > 0)  # zero (flat hand) is valid
    wild = np.random.default_rng(3).uniform(-400, 400, (50, 20))
    clipped = H.clip(wild)
    assert H.within_limits(clipped).all()
    assert not H.within_limits(wild).any()
    inside = (wild >= H.limits_deg[:, 0]) & (wild <= H.limits_deg[:, 1])
    np.testing.assert_array_equal(clipped[inside], wild[inside])


def test_coupling():
    a = np.random.default_rng(4).uniform(H.limits_deg[:, 0], H.limits_deg[:, 1], (30, 20))
    c = H.couple(a)
    for f in FINGERS[1:]:
        np.testing.assert_allclose(c[:, idx(f"{f}_dip_flex")], 2.0 / 3.0 * a[:, idx(f"{f}_pip_flex")])
    np.testing.assert_allclose(c[:, idx("thumb_ip_flex")], a[:, idx("thumb_mcp_flex")])
    free = [i for i, n in enumerate(JOINT_NAMES) if not n.endswith(("dip_flex", "ip_flex")) or n.endswith("pip_flex")]
    np.testing.assert_array_equal(c[:, free], a[:, free])
    np.testing.assert_array_equal(H.couple(c), c)  # idempotent
    assert H.is_coupled(c).all() and not H.is_coupled(a).any()
    assert H.within_limits(c).all()


def test_angles_from_dict_names_unknown_joints():
    a = H.angles_from_dict({"index_pip_flex": 30, "name": "x"})
    assert a[idx("index_pip_flex")] == 30 and a.sum() == 30
    with pytest.raises(KeyError, match="index_pip, thumb_flex"):
        H.angles_from_dict({"index_pip": 30, "thumb_flex": 1, "comment": "ignored"})
    with pytest.raises(ValueError, match="ring_pip_flex"):
        H.angles_from_dict({"ring_pip_flex": "ten"})


@pytest.mark.parametrize("key, nearest", [("Index_PIP_flex", "index_pip_flex"), ("indexpip_flex", "index_pip_flex"),
                                          ("little-mcp-abd", "little_mcp_abd"), ("pinky_pip_flex", "little_pip_flex"),
                                          ("thumb_ip", "thumb_ip_flex"), ("pip_flex", None)])
def test_misspelt_joint_names_are_refused_not_read_as_zero(key, nearest):
    # a joint spelt another way (case, separators, "pinky") would otherwise be dropped and its angle read as 0
    with pytest.raises(KeyError, match=f"unknown joint name\\(s\\): {key}") as e:
        H.angles_from_dict({key: 40.0, "name": "x"})
    assert (nearest is None and "nearest" not in e.value.args[0]) or f"nearest: {nearest}" in e.value.args[0]
    # keys that do not look like joints are still ignored, a bare finger name (a posture number?) among them
    a = H.angles_from_dict({"index_pip_flex": 30, "index": 3, "name": "fist", "comment": "c", "frame": 2, "time": 0.5})
    assert a[idx("index_pip_flex")] == 30 and a.sum() == 30


def test_describe_is_json():
    d = json.loads(json.dumps(H.describe()))
    assert [j["name"] for j in d["joints"]] == list(JOINT_NAMES)
    assert d["hand_length_mm"] == 185.0
    assert set(d["segments"]) == set(FINGERS)


def test_non_finite_angles_are_refused():
    with pytest.raises(ValueError, match="angles_deg holds NaN"):
        HandModel().fingertips(np.full(20, np.nan))

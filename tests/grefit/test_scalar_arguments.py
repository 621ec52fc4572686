"""Scalar arguments of the grefit API given as numpy 0-d arrays (``np.array(0.3)``, what ``np.asarray`` makes of
a number): taken as the number they hold, as before the input checks, and as psom's checks take them."""

from fractions import Fraction

import numpy as np
import pytest

from grefit._arrays import whole_number
from grefit.hand import JOINT_NAMES, HandModel
from grefit.posture import HandPosture
from grefit.render import RenderStyle
from grefit.rig import default_rig
from grefit.stereo import TipStereo

HAND = HandModel()


def test_rectify_takes_a_0d_alpha():
    rig = default_rig()
    want = rig.rectify(0.0)
    got = default_rig().rectify(np.array(0.0))
    np.testing.assert_array_equal(got.P1, want.P1)
    np.testing.assert_array_equal(got.P2, want.P2)


def test_render_style_takes_0d_numbers():
    style = RenderStyle(ambient=np.array(0.3), noise_sigma=np.array(2.0), blur_sigma=np.array(0.5),
                        specular=np.array(0.1), seed=np.array(7))
    assert (float(style.ambient), float(style.noise_sigma), float(style.blur_sigma)) == (0.3, 2.0, 0.5)
    assert style.seed == 7 and isinstance(style.seed, int)
    with pytest.raises(ValueError, match="ambient must be a fraction"):
        RenderStyle(ambient=np.array([0.3]))


def test_hand_posture_and_tip_stereo_take_0d_numbers():
    assert HandPosture(HAND, margin=np.array(0.1)).margin == 0.1
    stereo = TipStereo(default_rig(), lr_tol=np.array(1.5), min_score=np.array(0.5), color_sigma=np.array(20.0))
    assert (stereo.lr_tol, stereo.min_score, stereo.color_sigma) == (1.5, 0.5, 20.0)


def test_whole_numbers_as_0d_arrays():
    assert whole_number(np.array(3), "n") == 3
    assert whole_number(np.array(4.0), "n") == 4
    assert whole_number(10 ** 30, "n") == 10 ** 30  # an int float() would round is kept exact
    with pytest.raises(ValueError, match="n must be a whole number"):
        whole_number(np.array(4.5), "n")


def test_angles_from_dict_values():
    want = np.zeros(20)
    want[JOINT_NAMES.index("index_pip_flex")] = 30.0
    np.testing.assert_array_equal(HAND.angles_from_dict({"index_pip_flex": np.array(30.0)}), want)
    # a Fraction passed the real-number check and then failed in np.isfinite with numpy's TypeError
    with pytest.raises(ValueError, match="index_pip_flex must be a finite number"):
        HAND.angles_from_dict({"index_pip_flex": Fraction(1, 2)})

"""The grefit Python API used as an outside user would: odd but legitimate input gets the right answer,
wrong input a ValueError / TypeError naming the argument (not an error from numpy, OpenCV or torch inside)."""

import cv2
import numpy as np
import pytest
import torch

from grefit.detect.common import as_batch
from grefit.hand import JOINT_NAMES, HandModel
from grefit.posture import HandPosture, PostureTracker
from grefit.rig import PalmPose, StereoRig, default_palm_pose, default_rig

HAND = HandModel()


# -- grefit.hand: joint-name dicts ------------------------------------------------------------------------------


def test_angles_from_dict_takes_numpy_scalars():
    # np.float32 / np.int64 values (a dict built from an array) were refused as "not a finite number"
    want = np.zeros(20)
    want[JOINT_NAMES.index("index_pip_flex")] = 30.0
    want[JOINT_NAMES.index("thumb_cmc_abd")] = 12.0
    got = HAND.angles_from_dict({"index_pip_flex": np.float32(30.0), "thumb_cmc_abd": np.int64(12)})
    np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="index_pip_flex must be a finite number"):
        HAND.angles_from_dict({"index_pip_flex": np.bool_(True)})


@pytest.mark.parametrize("bad", [list(range(20)), np.arange(20.0), None, "index_pip_flex"])
def test_angles_from_dict_refuses_what_is_no_mapping(bad):
    # a list of 20 angles came back as 20 zeros (its integer keys ignored), None as "not iterable"
    with pytest.raises(TypeError, match="mapping must map joint names to degrees"):
        HAND.angles_from_dict(bad)



"""``grefit render ANGLES.csv --out VIDEO.mp4``: render a posture sequence to video.

``--view left|right`` renders through that camera of the rig; ``orbit``
through the left camera while the hand turns once about its own long axis
(through the palm centre) over the clip: an offline look at a reconstruction
from all sides.  ``--hand-length`` sets the size of the hand drawn (default
185 mm; the joint limits the CSV is checked against do not depend on it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from psom._cli import UsageError

from ._inputs import add_hand_length_argument, hand_from_args


def add_arguments(p):
    p.add_argument("angles", metavar="ANGLES.csv", help="CSV: a frame column and the 20 joint-angle columns (degrees)")
    p.add_argument("--rig", metavar="RIG.yaml", help="stereo rig (default data/rig.yaml)")
    p.add_argument("--out", required=True, metavar="VIDEO.mp4", help="output video (mp4v)")
    p.add_argument("--view", choices=("left", "right", "orbit"), default="left", help="camera (default left)")
    p.add_argument("--fps", type=float, default=30.0, metavar="F", help="frame rate (default 30)")
    add_hand_length_argument(p, "the hand drawn")
    p.add_argument("--palm", metavar="PALM.json", help="palm pose hand -> left camera (default data/palm_pose.json)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")


def orbit_pose(palm_pose, hand, phase):
    """Hand -> camera transform (4, 4) with the hand turned by ``phase`` turns about its y axis through the palm centre."""
    c = hand.keypoints(np.zeros(20))[[0, 9]].mean(axis=0)  # wrist and middle MCP: the palm centre
    phi = 2 * np.pi * phase
    R = np.array([[np.cos(phi), 0, np.sin(phi)], [0, 1, 0], [-np.sin(phi), 0, np.cos(phi)]])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, c - R @ c
    return palm_pose.matrix @ M


def run(args):
    from tqdm import tqdm

    from ..render import Renderer, RenderError
    from ..video import VideoSink
    from ._inputs import check_fps, check_writable, load_angles_csv, load_palm_pose, load_rig

    check_fps(args.fps)
    hand = hand_from_args(args)
    out = Path(args.out)
    if out.suffix.lower() != ".mp4":
        raise UsageError(f"--out must end in .mp4, got {out.name!r}")
    if not out.parent.is_dir():
        raise UsageError(f"folder does not exist: {out.parent}")
    rig, palm = load_rig(args.rig), load_palm_pose(args.palm)
    check_writable([out], args.force)
    _, angles = load_angles_csv(args.angles, hand)  # last of the checks: it may note columns it ignores
    try:
        renderer = Renderer(*rig.image_size, hand=hand)
    except (RenderError, ValueError) as e:  # no EGL, or views larger than this OpenGL renders
        raise UsageError(str(e)) from None
    n = len(angles)
    try:  # an odd image size is padded by a pixel (mp4v holds even sizes only); the sink drops a partial file
        with VideoSink(out, args.fps, rig.image_size, pad=True) as sink:
            for i, a in enumerate(tqdm(angles, desc="render", unit="frame", mininterval=0.5,
                                                 disable=getattr(args, "quiet", False))):
                if args.view == "orbit":
                    img = renderer.render_camera(a, rig.K1, orbit_pose(palm, renderer.hand, i / n), rig.image_size,
                                                 D=rig.D1).rgb
                else:
                    img = renderer.render(a, rig, args.view, palm).rgb
                sink.write(img)
    except OSError as e:
        raise UsageError(f"cannot write the video: {e}") from None
    print(f"wrote {n} frames to {out}")
    return 0

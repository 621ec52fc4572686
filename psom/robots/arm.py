"""A redundant 3-link, 4-DOF arm whose spare degree of freedom one PSOM resolves five ways.

After Walter, Noelker & Ritter, "The PSOM Algorithm and Applications",
sec. 3.2 and Fig. 10: one 5x5x5x5 PSOM, built once from 625 samples of the
arm's kinematics, tracks a slanted ellipse with the arm tip, and which of the
infinitely many joint solutions of each point it returns is chosen only by the
weights ``p`` of the best-match search: no retraining, no second network.

Units: lengths in metres, angles in **radians** in this module's Python API and
in the embedding (the soft-goal weights ``p = 0.01`` are relative to metres and
radians); degrees only where a report says so (``*_deg``, the CLI and JSON).

The arm
-------
Link 1 is a vertical column of height ``l1`` standing on the origin; joint 1
turns it about the vertical ``z`` axis by ``theta1`` (0: the arm's vertical
plane contains ``x``).  Three pitch joints with horizontal, parallel axes
follow: joint 2 (the shoulder, on top of the column) carries link 2, joint 3
link 3 (the middle segment), joint 4 link 4 (the distal segment, ending at the
tip).  In the arm's vertical plane

* ``theta2`` is the elevation of link 2 above the horizontal (positive up),
* ``theta3`` and ``theta4`` are flexion angles: positive bends link 3 (link 4)
  downwards relative to link 2 (link 3), like a finger curling.

So the elevations of the three links against the horizontal are
``phi2 = theta2``, ``phi3 = theta2 - theta3``, ``phi4 = theta2 - theta3 - theta4``
and the tip is ``r = (rho cos theta1, rho sin theta1, l1 + zeta)`` with
``rho = sum_i l_i cos phi_i`` and ``zeta = sum_i l_i sin phi_i`` (i = 2, 3, 4).

The embedding (10-D, like the paper's)
--------------------------------------
``x = (theta1, theta2, theta3, theta4, rx, ry, rz, c8, c9, c10)`` with

* ``c8 = (theta4 - theta3)^2``: the two distal joints flexed alike (rad^2);
* ``c9 = phi3 = theta2 - theta3``: the elevation of link 3 (the middle
  segment) against the horizontal; ``c9 = 0`` keeps it horizontal;
* ``c10 = phi4 + pi/2 = theta2 - theta3 - theta4 + pi/2``: the angle between
  the distal link 4 and the downward vertical, measured in the arm's vertical
  plane, positive when link 4 leans outwards (away from the column), negative
  when it leans inwards; ``|c10|`` is the unsigned angle to the vertical, and
  ``c10 = 0`` is a tip pointing straight down ("approach from above").  The
  signed angle keeps ``c10`` smooth where its goal is (an ``arccos`` would have
  a kink at 0).

``c8``, ``c9`` and ``c10`` are polynomials of degree <= 2 in the joint angles,
so a PSOM with 5 nodes per axis represents them (and the angles) exactly; only
the tip position ``r`` is approximated.

Changing the arm
----------------
Every function reads the module's constants when it is called: assign
:data:`LINKS_M`, change :data:`JOINT_RANGES_DEG` (in place or by assigning a
new (4, 2) array) or the path's :data:`PATH_CENTER`, :data:`PATH_SEMI_AXES`,
:data:`PATH_TILT_DEG`, and the kinematics, the DLS baseline, the node axes,
the self-motion, the goals, :func:`experiment` and its report follow.
:data:`REACH_M`, :data:`LIMITS` and :data:`HOME` are derived: reading them
gives the value of the current ``LINKS_M`` and ``JOINT_RANGES_DEG``;
assigning one (``arm.LIMITS = ...``, radians) overrides the derivation until
the assignment is deleted (an assigned ``LIMITS`` then also stands for the
joint ranges in degrees).  :func:`self_motion` assumes a base range narrower
than +-90 deg (it does not look for solutions with the tip behind the
column).  Networks already built keep the arm they were built from.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .._checks import integer, real_number
from .._nodes import _check_count, chebyshev_nodes, equidistant_nodes
from .._psom import PSOM
from .._search import Schedule
from ._derived import derived_constants

__all__ = [
    "LINKS_M", "REACH_M", "JOINT_NAMES", "JOINT_RANGES_DEG", "LIMITS", "HOME",
    "COMPONENTS", "THETA", "R", "C8", "C9", "C10",
    "MODES", "SCHEDULES", "NODE_KINDS", "FEASIBLE_TOL_DEG",
    "elevations", "forward", "joint_points", "jacobian", "embed", "embed_gradient",
    "self_motion", "node_axes", "search_margin", "build_psom", "fk_error",
    "PATH_CENTER", "PATH_SEMI_AXES", "PATH_TILT_DEG", "elliptical_path", "Goal", "mode_goal", "goal_residual", "goal_optimum",
    "Track", "track_psom", "track_dls", "evaluate", "experiment",
]

# -- the arm --------------------------------------------------------------------

#: Link lengths (m): column l1 (shoulder height), link 2, link 3, link 4 (distal).
#: Chosen: a table-top arm about a human arm's size.
LINKS_M = (0.30, 0.35, 0.30, 0.20)

#: ``REACH_M`` (derived on access, unless assigned): the reach (m), the
#: largest distance of the tip from the shoulder, l2 + l3 + l4 of the current
#: :data:`LINKS_M`.

JOINT_NAMES = ("base", "shoulder", "elbow", "wrist")

#: Joint ranges (deg).  Chosen modest (100 deg per pitch joint) so that the tip
#: position is smooth enough over the grid for 5 nodes per axis: the 5^4 PSOM
#: then approximates the forward kinematics to 0.16 mm mean, 0.4 mm max
#: (Chebyshev nodes, random joint angles; see :func:`fk_error`).
JOINT_RANGES_DEG = np.array([[-50.0, 50.0], [0.0, 100.0], [0.0, 100.0], [0.0, 100.0]])

#: ``LIMITS`` (derived on access, unless assigned): the current joint ranges
#: in radians, (4, 2).
#:
#: ``HOME`` (derived on access, unless assigned): the rest posture every
#: tracking run starts from, the middle of the current ranges (rad).

_DERIVED = {
    "REACH_M": lambda: float(_links()[1:].sum()),
    "LIMITS": lambda: np.radians(np.asarray(JOINT_RANGES_DEG, dtype=float)),
    "HOME": lambda: _limits().mean(axis=1),
}


# module.NAME for the derived names; _constant(NAME) inside: an assigned value, else the derived one
__getattr__, _constant = derived_constants(globals(), _DERIVED, __name__)


def _limits():
    """The current joint ranges in radians, (4, 2), checked: finite, lower < upper."""
    name = "LIMITS" if "LIMITS" in globals() else "JOINT_RANGES_DEG"
    lim = np.asarray(_constant("LIMITS"), dtype=float)
    if lim.size != 8:  # checked before the reshape: a (3, 2) range was numpy's "cannot reshape" naming neither
        raise ValueError(f"{name} must hold four (lower, upper) pairs, got shape {lim.shape}")
    lim = lim.reshape(4, 2)
    if not (np.all(np.isfinite(lim)) and np.all(lim[:, 0] < lim[:, 1])):
        shown = lim if name == "LIMITS" else np.degrees(lim)
        raise ValueError(f"{name} must hold finite (lower, upper) pairs with lower < upper, got {shown.tolist()}")
    return lim


def _links():
    """The current :data:`LINKS_M`, (4,) m, checked: column height >= 0, links 2-4 > 0, all finite."""
    try:
        links = np.asarray(LINKS_M, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"LINKS_M must be four lengths in metres, got {LINKS_M!r}") from None
    if links.shape != (4,) or not np.all(np.isfinite(links)) or links[0] < 0 or np.any(links[1:] <= 0):
        raise ValueError(f"LINKS_M must be four finite lengths in metres (l1 >= 0, l2, l3, l4 > 0), "
                         f"got {np.asarray(LINKS_M).tolist()}")
    return links


def _ranges_deg():
    """The joint ranges in degrees, (4, 2): :data:`JOINT_RANGES_DEG`, or an assigned ``LIMITS``."""
    lim = _limits()
    return np.degrees(lim) if "LIMITS" in globals() else np.asarray(JOINT_RANGES_DEG, dtype=float).reshape(4, 2)


def _home(home):
    """The start posture (rad), (4,), checked: a wrong shape was a numpy broadcast error in the DLS baseline."""
    h = np.asarray(_constant("HOME") if home is None else home, dtype=float)
    if h.shape != (4,) or not np.all(np.isfinite(h)):
        raise ValueError(f"home must be four finite joint angles in rad, got {np.asarray(h).tolist()}")
    return h

#: Names of the embedding's 10 components and their indices.
COMPONENTS = ("theta1", "theta2", "theta3", "theta4", "rx", "ry", "rz", "c8", "c9", "c10")
THETA, R = slice(0, 4), slice(4, 7)
C8, C9, C10 = 7, 8, 9


def _theta(theta):
    t = np.asarray(theta, dtype=float)
    if t.shape[-1:] != (4,):
        raise ValueError(f"theta must have shape (4,) or (N, 4), got {t.shape}")
    return t


def elevations(theta):
    """Elevations ``(phi2, phi3, phi4)`` of links 2, 3, 4 against the horizontal (rad), (..., 3)."""
    t = _theta(theta)
    p2 = t[..., 1]
    p3 = p2 - t[..., 2]
    p4 = p3 - t[..., 3]
    return np.stack([p2, p3, p4], axis=-1)


def forward(theta):
    """Forward kinematics: the tip position ``r`` (m) of joint angles ``theta`` (rad), (..., 4) -> (..., 3)."""
    t = _theta(theta)
    phi = elevations(t)
    L = _links()
    rho = np.cos(phi) @ L[1:]
    zeta = np.sin(phi) @ L[1:]
    return np.stack([rho * np.cos(t[..., 0]), rho * np.sin(t[..., 0]), L[0] + zeta], axis=-1)


def joint_points(theta):
    """The chain's points (m): foot, shoulder, joint 3, joint 4, tip; (..., 4) -> (..., 5, 3)."""
    t = _theta(theta)
    phi = elevations(t)
    L = _links()
    links = L[1:]
    zero = np.zeros(t.shape[:-1] + (1,))
    rho = np.concatenate([zero, zero, np.cumsum(links * np.cos(phi), axis=-1)], axis=-1)
    zeta = np.concatenate([zero, zero + L[0], L[0] + np.cumsum(links * np.sin(phi), axis=-1)], axis=-1)
    a = t[..., :1]
    return np.stack([rho * np.cos(a), rho * np.sin(a), zeta], axis=-1)


# d phi_i / d theta: rows phi2, phi3, phi4
_DPHI = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 1.0, -1.0, 0.0], [0.0, 1.0, -1.0, -1.0]])


def jacobian(theta):
    """The Jacobian ``dr/dtheta`` (m/rad) of :func:`forward`, (..., 4) -> (..., 3, 4)."""
    t = _theta(theta)
    phi = elevations(t)
    links = _links()[1:]
    rho = np.cos(phi) @ links
    drho = -(np.sin(phi) * links) @ _DPHI                 # (..., 4)
    dzeta = (np.cos(phi) * links) @ _DPHI
    c, s = np.cos(t[..., 0]), np.sin(t[..., 0])
    J = np.stack([c[..., None] * drho, s[..., None] * drho, dzeta], axis=-2)
    J[..., 0, 0] = -rho * s
    J[..., 1, 0] = rho * c
    return J


def embed(theta):
    """The 10-D embedding vectors ``x`` of joint angles ``theta`` (rad), (..., 4) -> (..., 10)."""
    t = _theta(theta)
    phi = elevations(t)
    c8 = (t[..., 3] - t[..., 2]) ** 2
    return np.concatenate([t, forward(t), np.stack([c8, phi[..., 1], phi[..., 2] + np.pi / 2], axis=-1)], axis=-1)


def embed_gradient(theta, k):
    """The gradient ``d x_k / d theta`` of embedding component ``k`` other than r, (..., 4) -> (..., 4)."""
    t = _theta(theta)
    if k in (R.start, R.start + 1, R.start + 2):
        return jacobian(t)[..., k - R.start, :]
    g = np.zeros(t.shape)
    if 0 <= k < 4:
        g[..., k] = 1.0
    elif k == C8:
        d = 2.0 * (t[..., 3] - t[..., 2])
        g[..., 2], g[..., 3] = -d, d
    elif k in (C9, C10):
        g[...] = _DPHI[k - C9 + 1]
    else:
        raise ValueError(f"no embedding component {k!r}: 0 <= k < 10")
    return g


def self_motion(r, n=3601):
    """All joint solutions of tip positions ``r`` within the joint ranges, sampled densely.

    The solutions of one reachable point form a curve (the self-motion): for
    each of ``n`` distal-link elevations ``phi4`` through the range the limits
    allow, the wrist (joint 4) follows from ``r`` and the two-link chain of
    links 2 and 3 reaching it has two closed-form solutions (elbow up or
    down).  Those within the joint ranges are kept.  ``theta1`` is
    ``atan2(ry, rx)``: the other candidate (tip behind the column) lies outside
    the +-50 deg base range.

    Parameters
    ----------
    r : (3,) or (N, 3) float, m
    n : int, samples of ``phi4`` (300 deg / (n - 1) apart: 0.083 deg by default)

    Returns
    -------
    theta : (N, 2 n, 4) float (or (2 n, 4) for one point)
        Candidate solutions; NaN rows are no solution.
    """
    _check_count(n)   # n = 1 sampled one end of the phi4 range only, n = 0 nothing, without a word
    r = np.asarray(r, dtype=float)
    single = r.ndim == 1
    r = np.atleast_2d(r)
    T = _solutions(r, _phi4_samples(n)[None, :])
    return T[0] if single else T


def _phi4_samples(n):
    """``n`` distal-link elevations (rad) through the range the joint limits allow."""
    lo, hi = _limits().T
    return np.linspace(lo[1] - hi[2] - hi[3], hi[1] - lo[2] - lo[3], n)


def _solutions(r, p4):
    """The joint solutions (N, 2 n, 4) of tips ``r`` (N, 3) at elevations ``p4`` (1 or N, n): elbow up, then down."""
    lo, hi = _limits().T
    l1, l2, l3, l4 = _links()
    th1 = np.arctan2(r[:, 1], r[:, 0])[:, None]
    rho = np.hypot(r[:, 0], r[:, 1])[:, None]
    wr = rho - l4 * np.cos(p4)
    wz = r[:, 2:3] - l1 - l4 * np.sin(p4)
    cos3 = (wr ** 2 + wz ** 2 - l2 ** 2 - l3 ** 2) / (2.0 * l2 * l3)
    reachable = np.abs(cos3) <= 1.0
    out = []
    for branch in (1.0, -1.0):
        t3 = branch * np.arccos(np.clip(cos3, -1.0, 1.0))          # flexion of joint 3
        t2 = np.arctan2(wz, wr) + np.arctan2(l3 * np.sin(t3), l2 + l3 * np.cos(t3))
        t4 = t2 - t3 - p4
        T = np.stack(np.broadcast_arrays(th1, t2, t3, t4), axis=-1)
        T[..., 1:] = (T[..., 1:] + np.pi) % (2.0 * np.pi) - np.pi
        ok = reachable & np.all((T >= lo - 1e-12) & (T <= hi + 1e-12), axis=-1)
        out.append(np.where(ok[..., None], T, np.nan))
    return np.concatenate(out, axis=1)


# -- the network ----------------------------------------------------------------

NODE_KINDS = ("chebyshev", "equidistant")


def node_axes(n=5, kind="chebyshev"):
    """Node coordinates (rad) per joint axis over the joint ranges: Chebyshev zeros or equidistant."""
    if kind not in NODE_KINDS:
        raise ValueError(f"kind must be one of {NODE_KINDS}, got {kind!r}")
    make = chebyshev_nodes if kind == "chebyshev" else equidistant_nodes
    return [make(n, lo, hi) for lo, hi in _limits()]


def search_margin(n=5, kind="chebyshev"):
    """The PSOM search-box margin that makes the box exactly the joint ranges.

    Chebyshev zeros lie inside the interval: the outer nodes span
    ``cos(pi / 2n)`` of it, so the box is widened by
    ``(1 / cos(pi / 2n) - 1) / 2`` of the node span on either side (2.6 % for
    n = 5).  Equidistant nodes include the limits: margin 0.  Either way the
    returned joint angles respect the joint limits.
    """
    if kind not in NODE_KINDS:
        raise ValueError(f"kind must be one of {NODE_KINDS}, got {kind!r}")
    _check_count(n)   # n = 0 was a ZeroDivisionError, n = 1 a margin of 10^15
    return (1.0 / np.cos(np.pi / (2 * n)) - 1.0) / 2.0 if kind == "chebyshev" else 0.0


def build_psom(n=5, kind="chebyshev"):
    """The n^4-node PSOM of :func:`embed` over the joint ranges (default 5x5x5x5 = 625 nodes, 10-D)."""
    return PSOM.from_function(node_axes(n, kind), embed, margin=search_margin(n, kind))


def fk_error(net, n=2000, seed=0):
    """How well the network's manifold approximates the kinematics: tip errors (m) at random joints.

    Returns ``(mean, max)`` of ``|w_r(theta) - forward(theta)|`` over ``n``
    uniformly random joint vectors within the ranges (the manifold's angle
    components reproduce ``theta`` exactly, so ``s = theta``).
    """
    rng = np.random.default_rng(seed)
    lim = _limits()
    T = rng.uniform(lim[:, 0], lim[:, 1], (n, 4))
    e = np.linalg.norm(net.manifold(T)[:, R] - forward(T), axis=1)
    return float(e.mean()), float(e.max())


# -- the task -------------------------------------------------------------------

#: The ellipse's centre (m), semi-axes (m) and tilt (deg).  Chosen in front of
#: the arm, reachable at every point, with parts where link 3 cannot be
#: horizontal (low and near points) and parts where the tip cannot point down
#: (the far, high points): the conflicts the paper's Fig. 10 shows.
PATH_CENTER = (0.50, 0.0, 0.35)
PATH_SEMI_AXES = (0.20, 0.12)
PATH_TILT_DEG = 35.0


def elliptical_path(n=120, center=None, semi_axes=None, tilt_deg=None):
    """``n`` points (m) of a slanted ellipse, once round, (n, 3).

    The major axis runs sideways (along ``y``), the minor axis in the
    ``x``-``z`` plane rising outwards at ``tilt_deg`` above the horizontal.
    Defaults: the current :data:`PATH_CENTER`, :data:`PATH_SEMI_AXES` and
    :data:`PATH_TILT_DEG`.
    """
    # checked: a NaN gave a NaN path, a wrong count a numpy broadcast or index error, 2.5 points 2
    center = _path_vector(PATH_CENTER if center is None else center, 3, "center (PATH_CENTER)")
    semi_axes = _path_vector(PATH_SEMI_AXES if semi_axes is None else semi_axes, 2, "semi_axes (PATH_SEMI_AXES)")
    if np.any(semi_axes < 0):
        raise ValueError(f"semi_axes (PATH_SEMI_AXES) must be lengths >= 0 in m, got {semi_axes.tolist()}")
    tilt_deg = real_number(PATH_TILT_DEG if tilt_deg is None else tilt_deg, "tilt_deg (PATH_TILT_DEG)")
    if not np.isfinite(tilt_deg):
        raise ValueError(f"tilt_deg (PATH_TILT_DEG) must be finite, got {tilt_deg}")
    n = integer(n, "n", 2)  # path points
    u = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    tilt = np.radians(tilt_deg)
    e1 = np.array([0.0, 1.0, 0.0])
    e2 = np.array([np.cos(tilt), 0.0, np.sin(tilt)])
    return np.asarray(center, float) + semi_axes[0] * np.cos(u)[:, None] * e1 + semi_axes[1] * np.sin(u)[:, None] * e2


def _path_vector(v, k, name):
    """``v`` as a (k,) float array of finite values, or a ValueError naming ``name``."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {k} numbers in m, got {v!r}") from None
    if a.shape != (k,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {k} finite numbers in m, got {np.asarray(v, dtype=object).tolist()}")
    return a


MODES = ("lazy", "angle", "coupled", "flat", "top")
SCHEDULES = ("fixed", "decay")

#: A goal counts as attainable at a path point when the best joint solution
#: reaching the point exactly misses it by less than this (deg; for the
#: coupled goal: |theta4 - theta3| below it).
FEASIBLE_TOL_DEG = 0.5


@dataclass(frozen=True)
class Goal:
    """A secondary goal: embedding component ``component`` should equal ``target`` with weight ``weight``.

    ``unit`` names the unit residuals are reported in ("deg" or "rad^2");
    ``scale`` converts from embedding units to it.
    """

    name: str
    component: int
    target: float
    weight: float
    unit: str
    scale: float

    @property
    def label(self):
        return COMPONENTS[self.component]


def mode_goal(mode, joint=4, angle_deg=75.0):
    """The secondary goal of a tracking mode (None for ``lazy``).

    * ``angle``: joint ``joint`` (2, 3 or 4) at ``angle_deg``, weight 1 (the
      angle is given like the position); 75 deg of theta4 is attainable all
      along the default path;
    * ``coupled``: ``x8 = 0``, ``p8 = 0.01``;
    * ``flat``: ``x9 = 0``, ``p9 = 0.01``;
    * ``top``: ``x10 = 0``, ``p10 = 0.01``.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    deg = 180.0 / np.pi
    if mode == "lazy":
        return None
    if mode == "angle":
        if joint not in (2, 3, 4):
            raise ValueError(f"the given joint must be 2, 3 or 4, got {joint!r}")
        lo, hi = _ranges_deg()[joint - 1]
        angle_deg = real_number(angle_deg, "angle_deg")
        if not lo <= angle_deg <= hi:
            raise ValueError(f"theta{joint} = {angle_deg} deg lies outside its range [{lo:g}, {hi:g}] deg")
        return Goal("angle", joint - 1, float(np.radians(angle_deg)), 1.0, "deg", deg)
    if mode == "coupled":
        return Goal("coupled", C8, 0.0, 0.01, "rad^2", 1.0)
    if mode == "flat":
        return Goal("flat", C9, 0.0, 0.01, "deg", deg)
    return Goal("top", C10, 0.0, 0.01, "deg", deg)


def goal_residual(theta, goal):
    """The goal's residual ``x_k(theta) - target`` in the goal's unit, (..., 4) -> (...)."""
    return (embed(theta)[..., goal.component] - goal.target) * goal.scale


#: path points whose self-motion samples are held at once (:func:`goal_optimum`, :func:`experiment`)
OPTIMUM_CHUNK = 256


def goal_optimum(path, goal, n=3601, solutions=None):
    """Per path point the smallest ``|residual|`` any exact joint solution attains (goal's unit).

    From the densely sampled self-motion (:func:`self_motion` with ``n``
    samples, or its result passed as ``solutions``): what the kinematics and
    the joint limits allow.  The best sample is refined on its branch between
    its two neighbours (:data:`OPTIMUM_REFINE` samples more): the sampled
    minimum alone stood up to 0.03 deg above the exact one, above what the
    baseline and the network reached.  NaN where a point is unreachable.
    """
    path = np.atleast_2d(np.asarray(path, dtype=float))
    if solutions is None:  # in chunks: the samples of one point take 2 n x 4 floats (230 kB by default)
        return np.concatenate([goal_optimum(path[i:i + OPTIMUM_CHUNK], goal, n, self_motion(path[i:i + OPTIMUM_CHUNK], n))
                               for i in range(0, len(path), OPTIMUM_CHUNK)])
    T = np.asarray(solutions, dtype=float)
    T = T[None] if T.ndim == 2 else T
    best, k = _residual_min(T, goal)
    n_s = T.shape[1] // 2
    if len(path) == len(T) and n_s >= 2:
        branch, j = k // n_s, k % n_s
        p4 = _phi4_samples(n_s)
        local = np.linspace(p4[np.maximum(j - 1, 0)], p4[np.minimum(j + 1, n_s - 1)], OPTIMUM_REFINE, axis=1)
        fine = _solutions(path, local)  # (N, 2 m, 4): the best sample's branch is half of it
        m = OPTIMUM_REFINE
        own = np.where((branch == 0)[:, None, None], fine[:, :m], fine[:, m:])
        best = np.minimum(best, _residual_min(own, goal)[0])  # inf for both where unreachable
    return np.where(np.isfinite(best), best, np.nan)


#: samples between the best self-motion sample's neighbours in :func:`goal_optimum`'s refinement
OPTIMUM_REFINE = 201


def _residual_min(T, goal):
    """The smallest ``|residual|`` (N,) over the candidate solutions ``T`` (N, K, 4) (inf where none), and its index."""
    res = np.abs(goal_residual(np.nan_to_num(T), goal))
    res[np.isnan(T[..., 0])] = np.inf
    return res.min(axis=1), res.argmin(axis=1)


def _feasible_tol(goal):
    tol = np.radians(FEASIBLE_TOL_DEG)
    return tol ** 2 if goal.component == C8 else tol * goal.scale


# -- tracking -------------------------------------------------------------------


@dataclass
class Track:
    """Joint angles (rad) returned along a path, and what it cost to find them."""

    theta: np.ndarray          # (N, 4)
    seconds: float
    iterations: np.ndarray     # (N,) iterations per point
    manifold_error: np.ndarray | None = None   # (N,) |w_r(s*) - r| (m): the goal as the network sees it
    converged: np.ndarray | None = None


def _path(path):
    """Tip targets (m) as an (N, 3) float array; one (3,) point is a path of one.

    A (3,) point used to be iterated as three scalar targets, each copied into rx, ry and rz.
    """
    p = np.asarray(path, dtype=float)
    if p.ndim == 1 and p.shape == (3,):
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"path must have shape (N, 3) (tip positions in m), got {np.shape(path)}")
    if not np.all(np.isfinite(p)):
        raise ValueError("path must be finite")
    return p


def _weights(goal, schedule, steps=10):
    p = np.zeros(len(COMPONENTS))
    p[R] = 1.0
    if goal is None:
        return p
    aux = np.zeros_like(p)
    aux[goal.component] = goal.weight
    if schedule == "fixed":
        return p + aux
    if schedule == "decay":
        return Schedule.decay(p, aux, steps=steps, kind="linear")
    raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")


def track_psom(net, path, goal=None, schedule="fixed", home=None, steps=10, restarts=1):
    """Track ``path`` with the PSOM: one best-match search per point, warm-started at the previous ``s*``.

    ``path`` holds the (N, 3) tip targets in m (a (3,) point is a path of one),
    as for :func:`track_dls` and :func:`evaluate`.

    The inputs are the tip position (``p_5..7 = 1``) and, for a goal, its
    component with the goal's weight: fixed, or (``schedule="decay"``)
    decaying linearly to 0 in ``steps`` iterations while the position weights
    stay, so that the last iterations minimise the position error alone.
    The first point starts at ``home`` and may restart from 4 nodes; later
    points from the previous ``s*`` and, where the search ends above the
    library's restart threshold (a soft goal the kinematics does not allow, or
    a poor local minimum), from ``restarts`` of the nearest nodes; the best
    trial wins.  A joint held at its limit by a soft goal is handled by the
    search's active set (the coordinate is frozen on the box).  ``home``
    (rad) defaults to the current :data:`HOME`.
    """
    path = _path(path)
    p = _weights(goal, schedule, steps)
    x = np.full(len(COMPONENTS), np.nan)
    if goal is not None:
        x[goal.component] = goal.target
    s = _home(home)
    theta = np.empty((len(path), 4))
    w_r = np.empty((len(path), 3))
    iters = np.empty(len(path), int)
    conv = np.empty(len(path), bool)
    t0 = time.perf_counter()
    for i, r in enumerate(path):
        x[R] = r
        res = net.complete(x, p, s0=s, max_restarts=4 if i == 0 else restarts)
        s = res.s
        theta[i], w_r[i] = res.x[THETA], res.x[R]
        iters[i], conv[i] = res.n_iter, res.converged
    seconds = time.perf_counter() - t0
    return Track(theta, seconds, iters, np.linalg.norm(w_r - path, axis=1), conv)


def track_dls(path, goal=None, home=None, damping=0.01, gain=0.3, max_iter=100, tol=1e-9):
    """The baseline: damped-least-squares IK with the goal's gradient projected into the null space.

    Per point, from the previous solution, iterate
    ``dtheta = J# e - gain (F - J# J) F grad h`` with ``J# = J^T (J J^T +
    damping^2 1)^-1`` (damping in m), ``e = r - forward(theta)`` and the
    secondary cost ``h = (x_k(theta) - target)^2 / 2`` of the same goal (none
    in lazy mode: plain DLS, the minimum-norm step), until the step is below
    ``tol`` (rad) or ``max_iter``.  Joint limits by clamping: a joint at its
    limit whose step points outwards is frozen for that iteration (its column
    of ``J`` and its entry of ``F = diag(free)`` set to 0) and the step is
    computed again.  Uses the exact kinematics: it shows what a textbook method
    does with the same goal, not what a 625-sample network can.  ``home``
    (rad) defaults to the current :data:`HOME`.
    """
    path = _path(path)
    max_iter = integer(max_iter, "max_iter", 1)  # 0 was an UnboundLocalError; 5.0 a TypeError as psom's counts
    for name, v in (("damping", damping), ("gain", gain), ("tol", tol)):
        if not (np.isfinite(real_number(v, name)) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    lo, hi = _limits().T
    th = np.clip(_home(home), lo, hi)
    links = _links()
    theta = np.empty((len(path), 4))
    iters = np.empty(len(path), int)
    conv = np.zeros(len(path), bool)
    damp = damping ** 2 * np.eye(3)
    t0 = time.perf_counter()
    for i, r in enumerate(path):
        for it in range(max_iter):
            tip, J = _tip_and_jacobian(th, links)
            e = r - tip
            grad = None
            if goal is not None:
                grad = (_component(th, goal.component) - goal.target) * embed_gradient(th, goal.component)
            free = np.ones(4)
            for _ in range(4):
                Jf = J * free
                Jp = Jf.T @ np.linalg.inv(Jf @ Jf.T + damp)
                step = Jp @ e
                if grad is not None:
                    step -= gain * (np.diag(free) - Jp @ Jf) @ (grad * free)
                blocked = (free > 0) & (((th <= lo) & (step < 0)) | ((th >= hi) & (step > 0)))
                if not blocked.any():
                    break
                free[blocked] = 0.0
            new = np.minimum(np.maximum(th + step, lo), hi)
            moved = np.max(np.abs(new - th))
            th = new
            if moved < tol:
                conv[i] = True
                break
        theta[i], iters[i] = th, it + 1
    return Track(theta, time.perf_counter() - t0, iters, None, conv)


def _tip_and_jacobian(th, links=None):
    """:func:`forward` and :func:`jacobian` of one joint vector (4,), in one pass (the baseline's inner loop).

    ``links``: l1 ... l4, (4,) (default: the current :data:`LINKS_M`).
    """
    L = _links() if links is None else links
    l1, links = L[0], L[1:]
    phi = _DPHI @ th
    cphi, sphi = np.cos(phi), np.sin(phi)
    rho, zeta = links @ cphi, links @ sphi
    drho, dzeta = -(sphi * links) @ _DPHI, (cphi * links) @ _DPHI
    c, s = np.cos(th[0]), np.sin(th[0])
    J = np.array([c * drho, s * drho, dzeta])
    J[0, 0], J[1, 0] = -rho * s, rho * c
    return np.array([rho * c, rho * s, l1 + zeta]), J


def _component(th, k):
    """Embedding component ``k`` (not r) of one joint vector (4,)."""
    if k < 4:
        return th[k]
    if k == C8:
        return (th[3] - th[2]) ** 2
    return _DPHI[k - C9 + 1] @ th + (np.pi / 2 if k == C10 else 0.0)


# -- evaluation -----------------------------------------------------------------


def evaluate(path, track, goal, optimum=None):
    """The report of one tracking run, on the forward kinematics of the returned angles.

    Lengths in metres (and as fractions of :data:`REACH_M`), angles in
    degrees, ``c8`` in rad^2.  ``secondary_residual`` is the mean ``|x_k -
    target|`` of the run's goal (None in lazy mode); ``residuals`` holds the
    mean of every goal's measure for comparison across modes (``c8``;
    ``|c9|``, ``|c10|`` in degrees).  ``optimum`` (from :func:`goal_optimum`)
    adds what the kinematics allows: its mean, the fraction of points where the
    goal is attainable and the run's mean residual on those points.
    ``joint_travel`` sums ``|theta_j(i+1) - theta_j(i)|`` over the path's
    consecutive points and the joints (deg; the first move from the rest
    posture is not counted).
    """
    path = _path(path)
    th = np.asarray(track.theta, dtype=float)
    if th.shape != (len(path), 4):
        raise ValueError(f"track.theta must have shape ({len(path)}, 4), one joint vector per path point, got {th.shape}")
    err = np.linalg.norm(forward(th) - path, axis=1)
    reach = float(_constant("REACH_M"))
    deg = 180.0 / np.pi
    travel = np.abs(np.diff(th, axis=0)).sum(axis=0) * deg
    E = embed(th)
    out = {
        "mean_position_error": float(err.mean()),
        "max_position_error": float(err.max()),
        "reach": reach,
        "mean_position_error_fraction": float(err.mean() / reach),
        "max_position_error_fraction": float(err.max() / reach),
        "secondary_goal": None,
        "secondary_unit": None,
        "secondary_residual": None,
        "secondary_residual_max": None,
        "joint_travel": float(travel.sum()),
        "joint_travel_unit": "deg",
        "joint_travel_per_joint": [float(v) for v in travel],
        "residuals": {
            "c8": float(E[:, C8].mean()),
            "c9_deg": float(np.abs(E[:, C9]).mean() * deg),
            "c10_deg": float(np.abs(E[:, C10]).mean() * deg),
        },
        "points": int(len(path)),
        "seconds": float(track.seconds),
        "ms_per_point": float(1e3 * track.seconds / len(path)),
        "mean_iterations": float(np.mean(track.iterations)),
        "converged_fraction": float(np.mean(track.converged)) if track.converged is not None else None,
    }
    if track.manifold_error is not None:
        out["mean_manifold_position_error"] = float(track.manifold_error.mean())
    if goal is not None:
        res = np.abs(goal_residual(th, goal))
        target = goal.target * goal.scale
        out.update({
            "secondary_goal": f"{goal.label} = {target:g} {goal.unit}, p = {goal.weight:g}",
            "secondary_unit": goal.unit,
            "secondary_residual": float(res.mean()),
            "secondary_residual_max": float(res.max()),
        })
        if optimum is not None:
            feas = optimum < _feasible_tol(goal)
            out.update({
                "secondary_optimum": float(np.nanmean(optimum)),
                "feasible_fraction": float(feas.mean()),
                "secondary_residual_feasible": float(res[feas].mean()) if feas.any() else None,
            })
    return out


def _names(values, choices, name):
    """``values`` (a name or a sequence of names, at least one) as a tuple, each one of ``choices``."""
    values = (values,) if isinstance(values, str) else tuple(values)
    if not values:
        raise ValueError(f"{name} must name at least one of {choices}")
    for v in values:
        if v not in choices:
            raise ValueError(f"{name} must be drawn from {choices}, got {v!r}")
    return values


def experiment(modes=MODES, schedules=SCHEDULES, n_points=120, joint=4, angle_deg=75.0,
               nodes="chebyshev", baseline=True):
    """Track the ellipse in each mode and schedule (and with the DLS baseline); the full report.

    ``modes`` and ``schedules`` are names from :data:`MODES` and
    :data:`SCHEDULES` (one name or a sequence of them).

    Returns
    -------
    report : dict
        ``{"modes": [...], "baseline": [...], "arm": ..., "network": ...,
        "path": ...}``; each row is :func:`evaluate`'s dict plus ``mode`` and
        ``schedule`` (``"none"`` in lazy mode, which has no goal to schedule;
        ``"null-space"`` for the baseline).  The lazy rows also carry
        ``lazy_feasible_residuals``: lazy mode's mean residual of each goal on
        the points where that goal is attainable.
    tracks : dict
        ``(mode, schedule) -> Track`` of every run, for figures.
    path : (n_points, 3) array
    """
    modes, schedules = _names(modes, MODES, "modes"), _names(schedules, SCHEDULES, "schedules")
    t0 = time.perf_counter()
    net = build_psom(5, nodes)
    build_s = time.perf_counter() - t0
    path = elliptical_path(n_points)
    # untimed: the first search pays the core's one-off start-up (compiled engine), which the first
    # mode's ms_per_point counted (4 ms against 0.35 for the rest)
    track_psom(net, path[:1])
    goals = {m: mode_goal(m, joint, angle_deg) for m in MODES}
    # the self-motion samples a chunk of points at a time: all of them at once took 1.6 MB a point
    # (5 GB for --points 3000)
    unreachable, optima = [], {m: [] for m, g in goals.items() if g is not None}
    for i in range(0, len(path), OPTIMUM_CHUNK):
        chunk = path[i:i + OPTIMUM_CHUNK]
        solutions = self_motion(chunk)
        unreachable.append(np.all(np.isnan(solutions[..., 0]), axis=1))
        for m in optima:
            optima[m].append(goal_optimum(chunk, goals[m], solutions=solutions))
    optima = {m: np.concatenate(v) for m, v in optima.items()}
    # every mode would report metres of error on a path the arm cannot reach, and a NaN optimum
    out = np.flatnonzero(np.concatenate(unreachable))
    if len(out):
        raise ValueError(f"the path (PATH_CENTER {list(PATH_CENTER)}, PATH_SEMI_AXES {list(PATH_SEMI_AXES)}, PATH_TILT_DEG "
                         f"{PATH_TILT_DEG}) leaves the arm's workspace within its joint ranges: {len(out)} of "
                         f"{len(path)} points unreachable, the first at {np.round(path[out[0]], 4).tolist()} m")
    rows, base_rows, tracks = [], [], {}
    for m in modes:
        for sched in (("none",) if goals[m] is None else schedules):
            tr = track_psom(net, path, goals[m], "fixed" if sched == "none" else sched)
            tracks[(m, sched)] = tr
            rows.append({"mode": m, "schedule": sched, **evaluate(path, tr, goals[m], optima.get(m))})
        if baseline:
            tr = track_dls(path, goals[m])
            tracks[(m, "null-space")] = tr
            base_rows.append({"mode": m, "schedule": "null-space", "method": "damped least squares + null-space projection",
                              **evaluate(path, tr, goals[m], optima.get(m))})
    # lazy mode's residual of each goal where that goal is attainable: the comparison the soft goals face
    for row in rows + base_rows:
        if row["mode"] == "lazy":
            tr = tracks[("lazy", row["schedule"])]
            row["lazy_feasible_residuals"] = {
                m: float(np.abs(goal_residual(tr.theta, goals[m]))[optima[m] < _feasible_tol(goals[m])].mean())
                for m in optima if np.any(optima[m] < _feasible_tol(goals[m]))}
    fk_mean, fk_max = fk_error(net)
    report = {
        "modes": rows,
        "baseline": base_rows,
        "arm": {"links": _links().tolist(), "reach": float(_constant("REACH_M")),
                "joint_ranges_deg": _ranges_deg().tolist(),
                "home_deg": np.degrees(_home(None)).tolist()},
        "network": {"shape": list(net.shape), "nodes": nodes, "dimension": net.d, "build_seconds": build_s,
                    "fk_error_mean": fk_mean, "fk_error_max": fk_max},
        "path": {"points": int(n_points), "center": list(PATH_CENTER), "semi_axes": list(PATH_SEMI_AXES),
                 "tilt_deg": float(PATH_TILT_DEG)},
    }
    if "angle" in modes:
        report["angle_goal"] = {"joint": joint, "angle_deg": angle_deg}
    return report, tracks, path

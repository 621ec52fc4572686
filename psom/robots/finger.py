"""A TUM-like 3-DOF hydraulic robot finger: joint angles, pistons, fingertip.

The finger follows the one of the hydraulic TUM hand in Walter, Noelker &
Ritter, "The PSOM Algorithm and Applications", sec. 3.1 (and Walter's thesis,
ch. 8): roughly the mobility of a human index finger scaled to about 110 %, a
cardanic base joint (sideways gyration and full flexion, "adduction" in the
paper) and two further, coupled joints: 3 degrees of freedom.  Every joint is
driven by a one-way hydraulic cylinder whose piston position ``c`` is measured.
Link lengths, joint ranges and the cylinder linkage of the real finger are not
published in what we found, so the numbers below are our own; each one states
where it comes from or that it is chosen.

Units: angles in degrees, lengths in millimetres, at every boundary.

Changing the finger
-------------------
Every function reads the module's constants when it is called, so a finger
of other proportions is one assignment away, e.g. ``F.KAPPA = 2 / 3``,
``F.JOINT_RANGES_DEG[2, 1] = 60`` (in place or by assigning a new (3, 2)
array), ``F.SCALE = 1.0`` or ``F.HAND_LENGTH_MM = 200``: the kinematics, the
pistons, the node axes and training sets, the search margin, the test sets,
:func:`ik_queries`, :func:`workspace_length` and everything in
:mod:`psom.robots.finger_eval` follow.  Two constants are derived:
:data:`LINKS_MM` (from ``SCALE``, ``HAND_LENGTH_MM`` and ``INDEX_FRACTIONS``)
and :data:`CYLINDERS` (from :data:`CYLINDER_GEOMETRY`, with each piston's zero
at its joint's current lower limit); reading them gives the value of the
current constants, and assigning them (``F.LINKS_MM = (50, 30, 20)``)
overrides the derivation until the assignment is deleted (``del F.LINKS_MM``).
:func:`workspace_length` is cached per set of constants: a change is picked up
without ``workspace_length.cache_clear()`` (which still works).  Networks
already built keep the finger they were built from.

Coordinates
-----------
The fingertip position ``r`` is relative to the base (MCP) joint centre, where
the two cardan axes intersect: ``x`` along the stretched finger, ``y``
sideways (the direction positive gyration turns the finger to), ``z`` out of
the back of the hand; flexion moves the tip towards ``-z``.

Kinematic chain (all joint angles 0 for the stretched finger)::

    r = Rz(theta_1) . Ry(theta_2) . [planar chain of the proximal, middle and
        distal phalanx with PIP angle theta_3 and DIP angle KAPPA * theta_3]

``theta_1`` (gyration) turns about the fixed palm normal ``z``; ``theta_2``
(base flexion) about the cardan cross' ``y`` axis; ``theta_3`` (PIP) drives
the distal pair, whose DIP follows through a coupling linkage.

The singular fully adducted pose
--------------------------------
At ``theta_2 = 90 deg, theta_3 = 0`` the whole finger lies on the gyration
axis: the fingertip no longer depends on ``theta_1``, the edge of the joint
grid contracts to a point (the paper's Fig. 6 arrow) and the gyration angle of
an inverse solution is undefined there.  More generally the gyration angle is
ill-determined wherever the tip lies close to the gyration axis (lever arm
``hypot(x, y)`` small) -- with the tip curled back behind the axis this is a
segment of the ``z`` axis, see :func:`lever_arm`.  Judge the inverse in
Cartesian space there; the joint-space metrics of :mod:`psom.robots.finger_eval`
leave such points out.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .._checks import integer, real_number
from .._nodes import chebyshev_nodes, equidistant_nodes
from ._derived import derived_constants

__all__ = [
    "HAND_LENGTH_MM", "SCALE", "INDEX_FRACTIONS", "LINKS_MM", "KAPPA",
    "JOINT_NAMES", "JOINT_RANGES_DEG", "Cylinder", "CYLINDER_GEOMETRY", "CYLINDERS",
    "COMPONENTS", "THETA", "PISTONS", "TIP",
    "pistons", "joints_from_pistons", "tip", "embed", "lever_arm",
    "workspace_length", "NODE_KINDS", "node_axes", "training_set", "build_psom", "search_margin",
    "grid_test_set", "random_test_set", "random_joints",
    "ik_queries", "IK_KINDS", "finger_embedding_7d", "EMBEDDING_7D", "IK_WEIGHTS_7D", "ik_psom_7d",
]

# -- dimensions ---------------------------------------------------------------

#: Hand length (wrist crease to middle fingertip) of the human model hand, mm.
#: Chosen: the middle of the 180-190 mm adult range (REFERENCE.md, human hand);
#: the same value as grefit's HandModel default.
HAND_LENGTH_MM = 185.0

#: The TUM finger has about 110 % of a human index finger's size (thesis ch. 8).
SCALE = 1.1

#: Index finger proximal / middle / distal phalanx as fractions of hand length
#: (Buchholz, Armstrong & Goldstein 1992, via REFERENCE.md; marked unverified there).
INDEX_FRACTIONS = (0.245, 0.143, 0.097)

#: Link lengths (proximal, middle, distal phalanx), mm: 49.9, 29.1, 19.7.
#: Derived on access: ``SCALE * HAND_LENGTH_MM * INDEX_FRACTIONS`` of the
#: current constants, unless assigned (see "Changing the finger" above).
#: (Bound by the module's ``__getattr__``; the name is listed in ``__all__``.)

#: DIP angle = KAPPA * PIP angle.  Chosen 1: the issue asks for two coupled
#: distal joints "through about 90 deg" each; a human finger is nearer 2/3
#: (Rijpkema & Girard 1991), a hydraulic finger couples by a linkage of its own.
KAPPA = 1.0

JOINT_NAMES = ("gyration", "flexion", "distal")

#: Joint ranges in degrees: gyration +-15 (thesis: "about +-15 deg"), base
#: flexion 0..90 ("full adduction", human MCP 0-90), coupled distal pair 0..90
#: (chosen, "through about 90 deg"; human PIP reaches 110).
JOINT_RANGES_DEG = np.array([[-15.0, 15.0], [0.0, 90.0], [0.0, 90.0]])

# -- the hydraulic linkage ----------------------------------------------------


@dataclass(frozen=True)
class Cylinder:
    """A cylinder between two mounting points on either side of one joint.

    Mount ``A`` sits on the proximal body at distance ``a`` from the joint
    axis, mount ``B`` on the distal body at distance ``b``; the angle between
    the two mounting arms is ``phi = phi0 + theta``.  The law of cosines gives
    the cylinder length ``l = sqrt(a^2 + b^2 - 2 a b cos(phi))`` and the piston
    position is ``c = l(theta) - l(theta_min)``, the stroke from the piston's
    position at the lower joint limit.  All values in mm and degrees; the
    arm angle stays inside (0, 180) deg, so ``c`` is monotonic in ``theta``
    (:func:`pistons` refuses joint ranges that would take it outside).
    """

    a: float
    b: float
    phi0: float
    theta_min: float

    def length(self, theta_deg):
        """Cylinder length in mm (law of cosines)."""
        phi = np.radians(self.phi0 + np.asarray(theta_deg, dtype=float))
        return np.sqrt(self.a ** 2 + self.b ** 2 - 2.0 * self.a * self.b * np.cos(phi))

    def piston(self, theta_deg):
        """Piston position ``c`` in mm (0 at the lower joint limit)."""
        return self.length(theta_deg) - self.length(self.theta_min)

    def angle(self, c_mm):
        """The joint angle (deg) of piston position ``c`` (the inverse of :meth:`piston`)."""
        ell = np.asarray(c_mm, dtype=float) + self.length(self.theta_min)
        cos_phi = (self.a ** 2 + self.b ** 2 - ell ** 2) / (2.0 * self.a * self.b)
        return np.degrees(np.arccos(np.clip(cos_phi, -1.0, 1.0))) - self.phi0


#: One cylinder per degree of freedom (all numbers chosen: miniature cylinders
#: that fit a 110 % finger, with mounting arms well away from 0 and 180 deg so
#: that the strokes are monotonic and noticeably non-linear):
#:  - gyration: palm (b = 36 mm) to the cardan cross (a = 8 mm), arm angle
#:    75..105 deg; stroke 4.1 mm.
#:  - flexion: cardan cross (b = 40 mm) to the proximal phalanx (a = 10 mm),
#:    40..130 deg; stroke 14.1 mm.
#:  - distal: inside the proximal phalanx (b = 30 mm) to the middle phalanx
#:    (a = 7 mm), 50..140 deg; stroke 9.6 mm; the DIP follows by the coupling.
#:
#: ``(a, b, phi0)`` per joint; :data:`CYLINDERS` adds each piston's zero, the
#: joint's current lower limit.
CYLINDER_GEOMETRY = ((8.0, 36.0, 90.0), (10.0, 40.0, 40.0), (7.0, 30.0, 50.0))

#: ``CYLINDERS`` (derived on access, unless assigned): one :class:`Cylinder`
#: per joint from :data:`CYLINDER_GEOMETRY`, ``theta_min`` the joint's lower
#: limit in the current :data:`JOINT_RANGES_DEG`, so that ``c = 0`` there.


def _ranges():
    """The current joint ranges, (3, 2) float degrees."""
    r = np.asarray(JOINT_RANGES_DEG, dtype=float)
    if r.shape != (3, 2):
        raise ValueError(f"JOINT_RANGES_DEG must have shape (3, 2), got {r.shape}")
    if not (np.all(np.isfinite(r)) and np.all(r[:, 0] < r[:, 1])):
        raise ValueError(f"JOINT_RANGES_DEG must hold finite (lower, upper) pairs with lower < upper, got {r.tolist()}")
    return r


def _links():
    """The current :data:`LINKS_MM`, (3,) float mm, checked: three finite positive lengths."""
    v = _constant("LINKS_MM")
    try:
        links = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"LINKS_MM must be three lengths in mm, got {v!r}") from None
    if links.shape != (3,) or not np.all(np.isfinite(links)) or np.any(links <= 0):
        raise ValueError(f"LINKS_MM must be three finite positive lengths in mm, got {np.asarray(v).tolist()}")
    return links


def _kappa():
    """The current :data:`KAPPA`, checked: one finite real number (a NaN gave NaN fingertips without a word)."""
    k = real_number(KAPPA, "KAPPA")
    if not np.isfinite(k):
        raise ValueError(f"KAPPA must be finite (DIP angle / PIP angle), got {k!r}")
    return k


def _geometry():
    """The current :data:`CYLINDER_GEOMETRY`, (3, 3) float, checked: three ``(a, b, phi0)``, a, b > 0 mm, finite."""
    g = CYLINDER_GEOMETRY
    try:
        arr = np.asarray(g, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"CYLINDER_GEOMETRY must be three (a, b, phi0) triples (mm, mm, deg), got {g!r}") from None
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)) or np.any(arr[:, :2] <= 0):
        raise ValueError(f"CYLINDER_GEOMETRY must be three finite (a, b, phi0) triples (mm, mm, deg) with "
                         f"a, b > 0, got {np.asarray(g, dtype=object).tolist()}")
    return arr


_DERIVED = {
    "LINKS_MM": lambda: tuple(float(SCALE * HAND_LENGTH_MM * f) for f in INDEX_FRACTIONS),
    "CYLINDERS": lambda: tuple(Cylinder(a=float(a), b=float(b), phi0=float(p), theta_min=float(lo))
                               for (a, b, p), lo in zip(_geometry(), _ranges()[:, 0])),
}


# module.NAME for the derived names; _constant(NAME) inside: an assigned value, else the derived one
__getattr__, _constant = derived_constants(globals(), _DERIVED, __name__)


#: The 9 components of a training tuple (theta, c, r) and their index slices.
COMPONENTS = ("theta1_deg", "theta2_deg", "theta3_deg", "c1_mm", "c2_mm", "c3_mm", "x_mm", "y_mm", "z_mm")
THETA, PISTONS, TIP = slice(0, 3), slice(3, 6), slice(6, 9)

# -- kinematics ---------------------------------------------------------------


def _joints(theta_deg):
    t = np.asarray(theta_deg, dtype=float)
    if t.shape[-1:] != (3,):
        raise ValueError(f"theta must have shape (3,) or (N, 3), got {t.shape}")
    return t


def _cylinders():
    """The current :data:`CYLINDERS`, checked against the current joint ranges.

    Outside (0, 180) deg of arm angle the cylinder length turns back (it is
    longest at 180 deg), so two joint angles would share one piston position
    and :func:`joints_from_pistons` would return the wrong one: refused.
    """
    cyls = tuple(_constant("CYLINDERS"))
    # a wrong count gave that many piston columns, a zero arm NaN joints, a negative one a reversed stroke
    if len(cyls) != 3 or not all(isinstance(c, Cylinder) and np.isfinite([c.a, c.b, c.phi0, c.theta_min]).all()
                                 and c.a > 0 and c.b > 0 for c in cyls):
        raise ValueError(f"CYLINDERS must be three Cylinder objects with finite a, b > 0 mm, got {cyls!r}")
    for name, cyl, (lo, hi) in zip(JOINT_NAMES, cyls, _ranges()):
        if not (0.0 < cyl.phi0 + lo and cyl.phi0 + hi < 180.0):
            raise ValueError(f"the {name} cylinder's arm angle phi0 + theta runs through {cyl.phi0 + lo:g}..{cyl.phi0 + hi:g} "
                             f"deg over JOINT_RANGES_DEG; it must stay inside (0, 180) deg for the piston to determine "
                             f"the joint (change CYLINDER_GEOMETRY's phi0 or the range)")
    return cyls


def pistons(theta_deg):
    """Piston positions ``c`` (mm) of joint angles ``theta`` (deg), (..., 3) -> (..., 3)."""
    t = _joints(theta_deg)
    return np.stack([cyl.piston(t[..., i]) for i, cyl in enumerate(_cylinders())], axis=-1)


def joints_from_pistons(c_mm):
    """Joint angles (deg) of piston positions (mm): the exact inverse of :func:`pistons`."""
    c = _joints(c_mm)
    return np.stack([cyl.angle(c[..., i]) for i, cyl in enumerate(_cylinders())], axis=-1)


def tip(theta_deg):
    """Forward kinematics: fingertip position ``r`` (mm) of ``theta`` (deg), (..., 3) -> (..., 3)."""
    t = np.radians(_joints(theta_deg))
    g, f, d = t[..., 0], t[..., 1], t[..., 2]
    l1, l2, l3 = _links()
    a2 = f + d
    a3 = f + (1.0 + _kappa()) * d
    u = l1 * np.cos(f) + l2 * np.cos(a2) + l3 * np.cos(a3)   # along the finger's plane
    w = l1 * np.sin(f) + l2 * np.sin(a2) + l3 * np.sin(a3)   # towards the palm
    return np.stack([u * np.cos(g), u * np.sin(g), -w], axis=-1)


def embed(theta_deg):
    """The 9-D tuples ``(theta, c, r)`` of joint angles ``theta``, (..., 3) -> (..., 9)."""
    t = _joints(theta_deg)
    return np.concatenate([t, pistons(t), tip(t)], axis=-1)


def lever_arm(r_mm):
    """Distance (mm) of fingertip positions from the gyration axis: 0 where theta_1 is undefined."""
    r = np.asarray(r_mm, dtype=float)
    return np.hypot(r[..., 0], r[..., 1])


@lru_cache(maxsize=32)
def _workspace_length(key):
    from scipy.spatial import ConvexHull

    axes = [np.linspace(lo, hi, k) for (lo, hi), k in zip(_ranges(), (31, 61, 61))]
    pts = tip(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3))
    hull = pts[ConvexHull(pts).vertices]
    d2 = ((hull[:, None, :] - hull[None, :, :]) ** 2).sum(-1)
    return float(np.sqrt(d2.max()))


def _workspace_key():
    """Everything :func:`tip` and the ranges depend on: the cache key of :func:`workspace_length`."""
    return (tuple(_links().tolist()), _kappa(), tuple(_ranges().ravel().tolist()))


def workspace_length():
    """The maximum workspace length (mm): the largest distance between two fingertip positions.

    Taken over a dense 31 x 61 x 61 joint grid through the full ranges (the
    extremes lie on the grid's border); the paper's finger has 160 mm.
    Cached per finger (link lengths, ``KAPPA``, joint ranges), so a changed
    constant is picked up at once; ``workspace_length.cache_clear()`` empties
    the cache.
    """
    return _workspace_length(_workspace_key())


workspace_length.cache_clear = _workspace_length.cache_clear
workspace_length.cache_info = _workspace_length.cache_info


# -- training and test sets ---------------------------------------------------

NODE_KINDS = ("equidistant", "chebyshev")


def node_axes(n, nodes="equidistant"):
    """Per-joint node angles (deg) of an n x n x n training grid.

    ``n`` may be an int or a 3-tuple (nodes per joint).  Equidistant nodes
    include the joint limits; Chebyshev nodes are the zeros
    ``cos((2j - 1) pi / 2n)`` scaled to each joint range (strictly inside it).
    """
    counts = (n,) * 3 if np.ndim(n) == 0 else tuple(n)
    if len(counts) != 3:
        raise ValueError(f"n must be an int or three ints, got {n!r}")
    if not all(isinstance(k, numbers.Integral) and not isinstance(k, bool) for k in counts):
        raise TypeError(f"n must be an int or three ints, got {n!r}")  # 2.5 would silently become 2
    if nodes == "equidistant":
        make = equidistant_nodes
    elif nodes == "chebyshev":
        make = chebyshev_nodes
    else:
        raise ValueError(f"nodes must be one of {NODE_KINDS}, got {nodes!r}")
    return [make(int(k), lo, hi) for k, (lo, hi) in zip(counts, _ranges())]


def training_set(n, nodes="equidistant", embedding=embed):
    """The training grid: node axes (deg) and the tuples at the nodes.

    Returns
    -------
    axes : list of 3 (n_i,) arrays, the joint angles of the nodes
    weights : (n_1, n_2, n_3, d) array, ``embedding`` of every node (9-D (theta, c, r) by default)
    """
    axes = node_axes(n, nodes)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    return axes, embedding(grid)


def search_margin(axes, extra=0.1):
    """The PSOM box margin that lets the search reach ``extra`` of each joint range past its limits.

    Equidistant nodes span the range, so this is ``extra``; Chebyshev nodes lie
    inside it and need more (e.g. 0.19 for n = 3).
    """
    m = 0.0
    for a, (lo, hi) in zip(axes, _ranges()):
        span = a[-1] - a[0]
        need = max(a[0] - (lo - extra * (hi - lo)), (hi + extra * (hi - lo)) - a[-1])
        m = max(m, need / span)
    return m


def build_psom(n, nodes="equidistant", local=None):
    """The finger's PSOM (or LocalPSOM with a ``local`` x local x local window) from n^3 samples."""
    from .._psom import PSOM, LocalPSOM

    if local is not None and (not isinstance(local, numbers.Integral) or isinstance(local, bool)):
        raise TypeError(f"local must be an int (the window's nodes per axis) or None, got {local!r}")
    axes, W = training_set(n, nodes)
    margin = search_margin(axes)
    if local is None:
        return PSOM(axes, W, margin=margin)
    return LocalPSOM(axes, W, window=int(local), margin=margin)


def grid_test_set(k=10):
    """The "banana" set: a k x k x k joint grid through the full ranges, (k^3, 3) deg; ``k >= 2``."""
    k = integer(k, "k", 2)   # k = 1 was one point at the lower limits
    axes = [np.linspace(lo, hi, k) for lo, hi in _ranges()]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def random_joints(n, rng):
    """``n`` joint configurations uniform in the joint ranges, (n, 3) deg."""
    lo, hi = _ranges().T
    return rng.uniform(lo, hi, (integer(n, "n", 0), 3))


def random_test_set(n=500, seed=0):
    """``n`` random reachable positions: joints uniform in their ranges (seeded), (n, 3) deg."""
    n, seed = integer(n, "n", 1), integer(seed, "seed", 0)
    return random_joints(n, np.random.default_rng(seed))


# -- hard inverse-kinematics queries (for benchmarks) -------------------------

IK_KINDS = ("random", "border", "singular")


def ik_queries(n, rng, with_kind=False):
    """A batch of hard inverse-kinematics queries: fingertip targets and their true joints.

    One third each (the remainder goes to ``random``), in this order:

    - ``random``: joints uniform in their ranges;
    - ``border``: uniform, then one to three joints moved to within 2 % of
      their range from a random limit (inside it): the workspace's faces,
      edges and corners, including the stretched-finger fold ``theta_3 = 0``;
    - ``singular``: near the fully adducted pose, ``theta_2`` in 86..90 deg and
      ``theta_3`` in 0..4 deg, ``theta_1`` uniform: the tip is within a few mm
      of the gyration axis, so ``theta_1`` is (nearly) undefined: compare
      these in Cartesian space.  Always within the current joint ranges
      (where they exclude that pose: the 4 deg next to the nearest limit).

    Parameters
    ----------
    n : int >= 1
    rng : numpy.random.Generator
    with_kind : bool
        Also return the kind (index into :data:`IK_KINDS`) of every query.

    Returns
    -------
    r : (n, 3) float, fingertip targets in mm (all reachable)
    theta : (n, 3) float, joint angles in deg that reach them
    kind : (n,) int, only with ``with_kind``
    """
    n = integer(n, "n", 1)
    lo, hi = _ranges().T
    span = hi - lo
    n_border = n_sing = n // 3
    n_rand = n - n_border - n_sing
    t_rand = random_joints(n_rand, rng)

    t_border = random_joints(n_border, rng)
    k = rng.integers(1, 4, n_border)
    order = np.argsort(rng.random((n_border, 3)), axis=1)
    pick = order < k[:, None]                                  # k random joints per query
    upper = rng.random((n_border, 3)) < 0.5
    inset = rng.uniform(0.0, 0.02, (n_border, 3)) * span
    at_limit = np.where(upper, hi - inset, lo + inset)
    t_border = np.where(pick, at_limit, t_border)

    f_lo, f_hi = _within(86.0, 90.0, lo[1], hi[1])
    d_lo, d_hi = _within(0.0, 4.0, lo[2], hi[2])
    t_sing = np.c_[rng.uniform(lo[0], hi[0], n_sing), rng.uniform(f_lo, f_hi, n_sing), rng.uniform(d_lo, d_hi, n_sing)]

    theta = np.concatenate([t_rand, t_border, t_sing])
    kind = np.repeat(np.arange(3), [n_rand, n_border, n_sing])
    out = (tip(theta), theta)
    return out + (kind,) if with_kind else out


def _within(a, b, lo, hi):
    """The interval [a, b] cut to the joint range [lo, hi]; where they do not meet, the piece of the range
    of the same width next to [a, b]."""
    if a > hi:
        return max(lo, hi - (b - a)), hi
    if b < lo:
        return lo, min(hi, lo + (b - a))
    return max(a, lo), min(b, hi)


#: The 7 components of :func:`finger_embedding_7d`.
EMBEDDING_7D = ("theta1_deg", "theta2_deg", "theta3_deg", "x_mm", "y_mm", "z_mm", "c3_mm")

#: Completion weights for the inverse kinematics in the 7-D embedding: r in, theta and c3 out.
IK_WEIGHTS_7D = np.array([0, 0, 0, 1, 1, 1, 0], dtype=float)


def finger_embedding_7d(theta_deg):
    """A 7-D embedding ``(theta, r, c_3)``: joints, fingertip and the distal piston.

    The distal cylinder's piston ``c_3`` is the seventh component: a measured
    quantity a controller reads, and the one that also fixes the coupled DIP.
    Used for the 4 x 4 x 5 benchmark network (:func:`ik_psom_7d`).
    """
    t = _joints(theta_deg)
    return np.concatenate([t, tip(t), pistons(t)[..., 2:3]], axis=-1)


def ik_psom_7d(shape=(4, 4, 5), nodes="chebyshev"):
    """The benchmark PSOM: a ``shape`` grid (default 4 x 4 x 5, five nodes on the distal pair) in 7-D.

    Query it with ``net.complete(np.c_[nan3, r, nan1], IK_WEIGHTS_7D)`` and
    targets from :func:`ik_queries`; ``.x[:, :3]`` are the joint angles.
    """
    from .._psom import PSOM

    axes, W = training_set(shape, nodes, embedding=finger_embedding_7d)
    return PSOM(axes, W, margin=search_margin(axes))

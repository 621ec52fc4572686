"""Triangle meshes of the hand model (trimesh): one closed mesh per segment.

Each moving segment is a tapered capsule, the convex hull of two spheres on
the segment's local ``+y`` axis: radius ``r0`` at its proximal joint and
``r1`` at its distal joint. The distal segment's end sphere is centred at
``l_distal − r_tip`` so that the pole of its cap, a vertex of the mesh, is
exactly the fingertip point of :mod:`grefit.hand`. The palm is the convex
hull of flattened spheres at the knuckles, the wrist and the thenar
eminence. Meshes are built in each segment's own frame; posing multiplies by
the frames from :meth:`HandModel.forward`.

Segment ids: segment ``k`` of :data:`grefit.hand.SEGMENT_NAMES` has id
``k + 1`` (0 is background in rendered id images): 1 palm, 2–4 thumb,
5–7 index, 8–10 middle, 11–13 ring, 14–16 little.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from ._arrays import float_array
from .hand import FINGERS, SEGMENT_NAMES, HandModel

__all__ = ["segment_meshes", "posed_scene", "export_mesh", "SKIN_RGB", "mesh_arrays"]

SKIN_RGB = (0.87, 0.67, 0.56)


def _sphere_points(center, radius, n_lat=10, n_lon=20, z_scale=1.0):
    """Points of a sphere (poles on the y axis, both included), (n, 3) metres."""
    lat = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    ring = np.stack([np.sin(la) * np.cos(lo), np.cos(la), np.sin(la) * np.sin(lo) * z_scale], -1)
    pts = np.vstack([[[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]], ring.reshape(-1, 3)])
    return np.asarray(center, dtype=float) + radius * pts


def _hull(points):
    m = trimesh.convex.convex_hull(np.asarray(points))
    m.fix_normals()
    return m


def _capsule(length, r0, r1, tip=False):
    """Tapered capsule along +y from 0 to ``length`` (to its surface if ``tip``)."""
    end = length - r1 if tip else length
    return _hull(np.vstack([_sphere_points((0, 0, 0), r0), _sphere_points((0, end, 0), r1)]))


def _palm(hand):
    """Palm mesh in the hand frame."""
    L = hand.hand_length_mm / 1000.0
    pts = []
    for f in FINGERS[1:]:
        mcp = hand._base[f][:3, 3]
        pts.append(_sphere_points(mcp - [0, 0.012 * L, 0], hand.radii[f][0] * 1.08, z_scale=1.15))
    for x in (0.10, -0.11):  # wrist, radial and ulnar side
        pts.append(_sphere_points((x * L, 0.03 * L, 0.0), 0.06 * L, z_scale=0.9))
    cmc = hand._base["thumb"][:3, 3]
    thumb_dir = hand._base["thumb"][:3, 1]
    pts.append(_sphere_points(cmc + 0.012 * L * thumb_dir, 0.062 * L, z_scale=1.0))
    hull = _hull(np.vstack(pts))
    # Loop subdivision rounds the hull's flat facets and sharp edges (it
    # shrinks the hull slightly; the sphere radii above allow for it).
    v, f = trimesh.remesh.subdivide_loop(hull.vertices, hull.faces, iterations=1)
    palm = trimesh.Trimesh(v, f, process=True)
    palm.fix_normals()
    return palm


@lru_cache(maxsize=8)
def _segment_meshes_cached(hand_length_mm):
    hand = HandModel(hand_length_mm)
    meshes = [_palm(hand)]
    for f in FINGERS:
        lengths = list(hand.segment_lengths[f].values())[1:]
        r = hand.radii[f]
        for k in range(3):
            meshes.append(_capsule(lengths[k], r[k], r[k + 1], tip=(k == 2)))
    return tuple(meshes)


def segment_meshes(hand=None):
    """The 16 segment meshes, each in its own segment frame.

    Parameters
    ----------
    hand : HandModel, optional
        Default: ``HandModel()`` (185 mm).

    Returns
    -------
    list of trimesh.Trimesh
        16 closed meshes in :data:`SEGMENT_NAMES` order (metres; the palm in
        the hand frame). Copies: safe to modify.
    """
    L = (hand or HandModel()).hand_length_mm
    return [m.copy() for m in _segment_meshes_cached(L)]


def mesh_arrays(hand=None):
    """Flat vertex arrays for rendering.

    Returns
    -------
    positions : ndarray, shape (V, 3) float32
        Vertex positions in their segment frames, metres.
    normals : ndarray, shape (V, 3) float32
        Unit vertex normals in their segment frames.
    segment : ndarray, shape (V,) float32
        Segment index (0–15) of each vertex.
    faces : ndarray, shape (F, 3) uint32
        Triangles indexing the vertex arrays.
    """
    pos, nrm, seg, faces = [], [], [], []
    offset = 0
    for k, m in enumerate(_segment_meshes_cached((hand or HandModel()).hand_length_mm)):
        pos.append(m.vertices)
        nrm.append(m.vertex_normals)
        seg.append(np.full(len(m.vertices), k))
        faces.append(m.faces + offset)
        offset += len(m.vertices)
    return (
        np.vstack(pos).astype(np.float32),
        np.vstack(nrm).astype(np.float32),
        np.concatenate(seg).astype(np.float32),
        np.vstack(faces).astype(np.uint32),
    )


def posed_scene(angles_deg, hand=None, transform=None, skin_rgb=SKIN_RGB):
    """The hand posed at ``angles_deg`` as a trimesh scene, one node per segment.

    Parameters
    ----------
    angles_deg : array_like, shape (20,)
        Joint angles, degrees.
    hand : HandModel, optional
    transform : array_like, shape (4, 4), optional
        Applied after posing (e.g. ``PalmPose.matrix``: hand -> camera frame).
    skin_rgb : tuple of 3 floats in [0, 1]

    Returns
    -------
    trimesh.Scene
        Geometry named by :data:`SEGMENT_NAMES`; each mesh's ``metadata``
        holds ``segment_id`` (1–16, as in rendered id images).
    """
    hand = hand or HandModel()
    if np.shape(angles_deg) != (20,):  # forward() takes a batch: a (B, 20) one was posed as its first posture
        raise ValueError(f"angles_deg must have shape (20,) (one posture), got {np.shape(angles_deg)}")
    frames = hand.forward(angles_deg)[0]
    if transform is not None:
        M = float_array(transform, "transform")
        if M.shape != (4, 4) or not np.all(np.isfinite(M)):
            raise ValueError(f"transform must be a finite (4, 4) homogeneous matrix, got shape {M.shape}")
        frames = M @ frames
    rgba = np.array([*skin_rgb, 1.0]) * 255
    scene = trimesh.Scene()
    for k, m in enumerate(segment_meshes(hand)):
        m.apply_transform(frames[k])
        m.visual.face_colors = np.tile(rgba.astype(np.uint8), (len(m.faces), 1))
        m.metadata["segment_id"] = k + 1
        m.metadata["name"] = SEGMENT_NAMES[k]
        scene.add_geometry(m, geom_name=SEGMENT_NAMES[k], node_name=SEGMENT_NAMES[k])
    return scene


def export_mesh(path, angles_deg=None, hand=None, transform=None):
    """Write the posed hand as GLB (``.glb``) or OBJ (``.obj``).

    Parameters
    ----------
    path : str or Path
        Output file; the suffix picks the format.
    angles_deg : array_like, shape (20,), optional
        Default: the flat open hand (all zeros).

    Returns
    -------
    Path
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("glb", "obj"):
        raise ValueError(f"mesh export supports .glb and .obj, got {path.name!r}")
    angles = np.zeros(20) if angles_deg is None else np.asarray(angles_deg, dtype=float)
    scene = posed_scene(angles, hand=hand, transform=transform)
    from .rig import atomic_write

    data = scene.export(file_type=fmt)
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(data if isinstance(data, bytes) else data.encode()))
    return path


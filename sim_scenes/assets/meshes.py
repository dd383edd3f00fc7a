"""Small closed meshes for assets: surfaces of revolution and (arcs of) tori, outward normals."""

from __future__ import annotations

import numpy as np


def _orient_outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip all faces if the mesh's signed volume is negative (faces built consistently)."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    vol = np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() / 6.0
    return faces if vol > 0 else faces[:, ::-1].copy()


def lathe_mesh(profile, segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Closed surface of revolution about the z axis from a (r, z) profile.

    If the profile starts and ends on the axis (r = 0) it is an open polyline closed by the two
    poles (a solid such as a pot with a recessed top); otherwise it is a closed loop (a ring
    such as a lampshade wall). Returns (vertices (V, 3) float64, faces (F, 3) int32) with
    outward normals.
    """
    prof = np.asarray(profile, float)
    on_axis = prof[:, 0] <= 1e-9
    closed_loop = not (on_axis[0] and on_axis[-1])
    ang = 2 * np.pi * np.arange(segments) / segments
    ca, sa = np.cos(ang), np.sin(ang)
    verts: list[np.ndarray] = []
    index_of: list[int | np.ndarray] = []
    n = 0
    for (r, z), pole in zip(prof, on_axis):
        if pole:
            verts.append(np.array([[0.0, 0.0, z]]))
            index_of.append(n)
            n += 1
        else:
            verts.append(np.stack([r * ca, r * sa, np.full(segments, z)], axis=1))
            index_of.append(np.arange(n, n + segments))
            n += segments
    pairs = [(i, i + 1) for i in range(len(prof) - 1)]
    if closed_loop:
        pairs.append((len(prof) - 1, 0))
    k = np.arange(segments)
    k2 = (k + 1) % segments
    faces = []
    for a, b in pairs:
        A, B = index_of[a], index_of[b]
        if isinstance(A, np.ndarray) and isinstance(B, np.ndarray):
            faces.append(np.stack([A[k], B[k], B[k2]], 1))
            faces.append(np.stack([A[k], B[k2], A[k2]], 1))
        elif isinstance(B, np.ndarray):  # pole → ring
            faces.append(np.stack([np.full(segments, A), B[k], B[k2]], 1))
        elif isinstance(A, np.ndarray):  # ring → pole
            faces.append(np.stack([A[k], np.full(segments, B), A[k2]], 1))
    V = np.concatenate(verts, 0)
    F = np.concatenate(faces, 0).astype(np.int32)
    return V, _orient_outward(V, F).astype(np.int32)


def torus_mesh(
    major_radius: float, minor_radius: float, arc: float = 2 * np.pi, major_segments: int = 24, minor_segments: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """A torus (or an arc of one, capped at both ends) around the local z axis, the arc
    starting at angle −arc/2 from +x. Returns (vertices, faces) with outward normals."""
    full = arc >= 2 * np.pi - 1e-9
    n_rings = major_segments if full else major_segments + 1
    th = (np.arange(n_rings) / major_segments) * arc - (0 if full else arc / 2)
    ph = 2 * np.pi * np.arange(minor_segments) / minor_segments
    radial = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], 1)  # (R, 3)
    ring_c = major_radius * radial
    V = ring_c[:, None, :] + minor_radius * (
        np.cos(ph)[None, :, None] * radial[:, None, :] + np.sin(ph)[None, :, None] * np.array([0, 0, 1.0])
    )
    V = V.reshape(-1, 3)
    idx = np.arange(n_rings * minor_segments).reshape(n_rings, minor_segments)
    j = np.arange(minor_segments)
    j2 = (j + 1) % minor_segments
    faces = []
    ring_pairs = [(i, (i + 1) % n_rings) for i in range(n_rings if full else n_rings - 1)]
    for a, b in ring_pairs:
        faces.append(np.stack([idx[a, j], idx[b, j], idx[b, j2]], 1))
        faces.append(np.stack([idx[a, j], idx[b, j2], idx[a, j2]], 1))
    if not full:
        centres = np.stack([ring_c[0], ring_c[-1]])
        c0, c1 = len(V), len(V) + 1
        V = np.concatenate([V, centres], 0)
        faces.append(np.stack([np.full(minor_segments, c0), idx[0, j], idx[0, j2]], 1))
        faces.append(np.stack([np.full(minor_segments, c1), idx[-1, j2], idx[-1, j]], 1))
    F = np.concatenate(faces, 0).astype(np.int32)
    return V, _orient_outward(V, F).astype(np.int32)

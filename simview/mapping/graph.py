"""The triangle mesh as a graph of faces: normals, areas, colours and the adjacency between them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True)
class FaceGraph:
    """Per-face geometry and the face adjacency of a triangle mesh.

    Attributes:
        vertices: (V, 3) float64 positions in metres (y up).
        faces: (F, 3) int64 vertex indices.
        vertex_colors: (V, 3) uint8.
        normals: (F, 3) float64 unit face normals (right-hand rule of the winding).
        areas: (F,) float64 face areas in m².
        centroids: (F, 3) float64.
        colors: (F, 3) float64 mean vertex colour in [0, 1].
        pairs: (E, 2) int64 faces sharing an edge (each pair once, i < j).
        cos_angle: (E,) float64 cosine of the angle between the pair's normals.
        convex: (E,) bool: the surface bends away from the normals there (a ridge, not a valley).
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_colors: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    centroids: np.ndarray
    colors: np.ndarray
    pairs: np.ndarray
    cos_angle: np.ndarray
    convex: np.ndarray

    @classmethod
    def build(cls, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray) -> FaceGraph:
        """The graph of a mesh (vectorised; edges shared by more than two faces pair them all).

        Args:
            vertices: (V, 3) float positions.
            faces: (F, 3) int indices.
            colors: (V, 3) uint8 vertex colours.
        """
        v = np.asarray(vertices, np.float64)
        f = np.asarray(faces, np.int64)
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(cross, axis=1)
        normals = cross / np.maximum(norm, 1e-20)[:, None]
        cen = tri.mean(axis=1)
        fcol = np.asarray(colors, np.float64)[f].mean(axis=1) / 255.0
        # every directed edge (a, b) with a < b, keyed, sorted: runs of one key share the edge
        e = np.sort(np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1), axis=2)
        key = e[..., 0].reshape(-1) * (len(v) + 1) + e[..., 1].reshape(-1)
        owner = np.repeat(np.arange(len(f)), 3)
        order = np.argsort(key, kind="stable")
        ks, ow = key[order], owner[order]
        same = ks[1:] == ks[:-1]
        pairs = np.stack([ow[:-1][same], ow[1:][same]], axis=1)
        pairs = np.sort(pairs[pairs[:, 0] != pairs[:, 1]], axis=1)
        pairs = np.unique(pairs, axis=0) if len(pairs) else pairs.reshape(0, 2)
        a, b = pairs[:, 0], pairs[:, 1]
        cos = np.clip(np.einsum("ij,ij->i", normals[a], normals[b]), -1.0, 1.0)
        convex = np.einsum("ij,ij->i", cen[b] - cen[a], normals[b] - normals[a]) > 0
        return cls(v, f, np.asarray(colors, np.uint8), normals, 0.5 * norm, cen, fcol, pairs,
                   cos, convex)  # fmt: skip

    def components(self, mask: np.ndarray) -> np.ndarray:
        """(F,) int64 connected-component label of the faces in ``mask`` (−1 outside it)."""
        n = len(self.faces)
        keep = mask[self.pairs[:, 0]] & mask[self.pairs[:, 1]]
        p = self.pairs[keep]
        g = coo_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(n, n))
        _, lab = connected_components(g, directed=False)
        out = np.full(n, -1, np.int64)
        idx = np.flatnonzero(mask)
        _, out[idx] = np.unique(lab[idx], return_inverse=True)
        return out


__all__ = ["FaceGraph"]

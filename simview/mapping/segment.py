"""Class-agnostic instances of a fused mesh: structure apart, the rest over-segmented and merged.

1. **Structure** (:mod:`simview.mapping.planes`): floors, ceilings, walls; each plane becomes one
   instance of that category.
2. **Over-segmentation**: Felzenszwalb & Huttenlocher's graph segmentation (IJCV 2004) on the
   graph of the remaining faces, as ScanNet's mesh segmentator does on vertices. An edge joins two
   faces sharing a mesh edge; its weight is ``(1 − cos θ)`` of their normals (squared where the
   surface is convex, so ridges cut less than valleys) plus ``color_weight`` × their RGB distance
   (in [0, 1], over √3). Edges are taken in increasing weight; two components merge when the
   edge weighs at most ``min(Int(A) + k/|A|, Int(B) + k/|B|)`` (Int = the heaviest edge inside,
   |·| = faces). Components under ``min_segment_faces`` then join their neighbour across the
   lightest edge (ScanNet's second pass).
3. **Objects**: neighbouring segments (sharing a mesh edge: *connectivity*) are merged, closest
   mean colour first (average linkage: the merged pieces' area-weighted mean colours are compared),
   while their mean colours differ by at most ``merge_color``. Pieces of one material meeting at a
   crease (a chair's seat and back) become one object; two touching objects of different colour
   stay two. *Support*: a piece whose bottom rests on the top of another, with its footprint
   inside the other's (a TV on a cabinet, a lamp on a table), is not merged with it by colour.
   Then *size*: an object under ``min_object_area`` m² joins the neighbour it shares the longest
   boundary with (a small piece resting on or against a larger one), and one with no neighbour
   is dropped (id 0: fusion noise).

Known limits: two touching objects of the same colour become one; objects flush against a wall
share the wall's plane only if their colour matches it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from simview.mapping.graph import FaceGraph
from simview.mapping.planes import Plane, PlaneConfig, structural_planes

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SegmentConfig:
    """Settings of the segmentation (see the module docstring).

    Attributes:
        k: Felzenszwalb-Huttenlocher's scale (larger = larger segments; docs/mapping.md: tuning).
        color_weight: weight of the colour distance against the normal term.
        min_segment_faces: smallest over-segment, faces.
        merge_color: largest mean-colour distance of neighbouring segments merged into one object.
        min_object_area: m²; smaller objects join their neighbour or are dropped.
        support: never merge by colour a piece whose bottom rests on the top of another and
            whose footprint lies inside the other's (a TV on a cabinet), within
            ``support_tolerance`` metres.
        support_tolerance: metres, see ``support``.
        planes: structural-surface settings.
    """

    k: float = 0.05
    color_weight: float = 1.0
    min_segment_faces: int = 30
    merge_color: float = 0.25
    min_object_area: float = 0.08
    support: bool = True
    support_tolerance: float = 0.06
    planes: PlaneConfig = field(default_factory=PlaneConfig)


@dataclass(frozen=True)
class Segmentation:
    """Face labels of a segmented mesh.

    Attributes:
        face_instance: (F,) int32 instance id per face (0 = dropped).
        categories: instance id → ``"floor"``, ``"ceiling"``, ``"wall"`` or ``"object"``.
        segments: over-segments before merging (objects only).
        planes: the structural planes, in id order.
    """

    face_instance: np.ndarray
    categories: dict[int, str]
    segments: int
    planes: list[Plane]


def edge_weights(g: FaceGraph, color_weight: float) -> np.ndarray:
    """(E,) float64 weights of the face graph's edges (see the module docstring)."""
    wn = 1.0 - g.cos_angle
    wn = np.where(g.convex, wn * wn, wn)
    a, b = g.pairs[:, 0], g.pairs[:, 1]
    wc = np.linalg.norm(g.colors[a] - g.colors[b], axis=1) / np.sqrt(3.0)
    return wn + color_weight * wc


def _find(parent: list[int], x: int) -> int:
    root = x
    while parent[root] != root:
        root = parent[root]
    while parent[x] != root:
        parent[x], x = root, parent[x]
    return root


def felzenszwalb(
    n: int, pairs: np.ndarray, weights: np.ndarray, k: float, min_size: int
) -> np.ndarray:
    """Felzenszwalb-Huttenlocher segmentation of a graph.

    Args:
        n: nodes.
        pairs: (E, 2) int node pairs.
        weights: (E,) float edge weights.
        k: scale of the threshold k / |C|.
        min_size: components smaller than this join a neighbour (second pass, same edge order).

    Returns:
        (n,) int64 labels 0..S-1, numbered by first node.
    """
    order = np.argsort(weights, kind="stable")
    ea = pairs[order, 0].tolist()
    eb = pairs[order, 1].tolist()
    ws = weights[order].tolist()
    parent = list(range(n))
    size = [1] * n
    thresh = [k] * n
    for a, b, w in zip(ea, eb, ws, strict=True):
        ra, rb = _find(parent, a), _find(parent, b)
        if ra != rb and w <= thresh[ra] and w <= thresh[rb]:
            if size[ra] < size[rb]:
                ra, rb = rb, ra
            parent[rb] = ra
            size[ra] += size[rb]
            thresh[ra] = w + k / size[ra]
    for a, b in zip(ea, eb, strict=True):
        ra, rb = _find(parent, a), _find(parent, b)
        if ra != rb and (size[ra] < min_size or size[rb] < min_size):
            if size[ra] < size[rb]:
                ra, rb = rb, ra
            parent[rb] = ra
            size[ra] += size[rb]
    roots = np.array([_find(parent, i) for i in range(n)], np.int64)
    _, first, lab = np.unique(roots, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))
    return rank[lab]


def _boundaries(lab: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique label pairs (i < j) that share mesh edges, and how many edges each."""
    la, lb = lab[pairs[:, 0]], lab[pairs[:, 1]]
    keep = (la >= 0) & (lb >= 0) & (la != lb)
    p = np.sort(np.stack([la[keep], lb[keep]], axis=1), axis=1)
    if not len(p):
        return p.reshape(0, 2), np.zeros(0, np.int64)
    uniq, counts = np.unique(p, axis=0, return_counts=True)
    return uniq, counts


def _segment_boxes(g: FaceGraph, seg: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) lower and upper corners of each segment's faces."""
    tri = g.vertices[g.faces]
    sel = np.flatnonzero(seg >= 0)
    order = sel[np.argsort(seg[sel], kind="stable")]
    starts = np.searchsorted(seg[order], np.arange(n))
    lo = np.minimum.reduceat(tri[order].min(axis=1), starts, axis=0)
    hi = np.maximum.reduceat(tri[order].max(axis=1), starts, axis=0)
    return lo, hi


def merge_objects(g: FaceGraph, seg: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """Merge over-segments into objects by colour, then by size (see the module docstring).

    Args:
        g: the face graph.
        seg: (F,) int64 segment per face, −1 for structure.
        cfg: settings.

    Returns:
        (F,) int64 object label per face (−1 structure or dropped), numbered 0.. by first face.
    """
    n = int(seg.max()) + 1 if (seg >= 0).any() else 0
    if n == 0:
        return seg.copy()
    sel = seg >= 0
    area = np.bincount(seg[sel], weights=g.areas[sel], minlength=n)
    csum = np.stack(
        [
            np.bincount(seg[sel], weights=g.areas[sel] * g.colors[sel, c], minlength=n)
            for c in range(3)
        ],
        axis=1,
    )
    parent = list(range(n))
    rag, counts = _boundaries(seg, g.pairs)
    mean = csum / np.maximum(area, 1e-12)[:, None]
    dist = np.linalg.norm(mean[rag[:, 0]] - mean[rag[:, 1]], axis=1) / np.sqrt(3.0)
    asum, cs = area.tolist(), [row for row in csum]
    lo, hi = _segment_boxes(g, seg, n)
    tol = cfg.support_tolerance

    def rests_on(a: int, b: int) -> bool:
        """Piece b stands on piece a: b's bottom at a's top, b's footprint inside a's."""
        if abs(lo[b][1] - hi[a][1]) > tol:
            return False
        return bool(np.all(lo[b][[0, 2]] >= lo[a][[0, 2]] - tol) and
                    np.all(hi[b][[0, 2]] <= hi[a][[0, 2]] + tol))  # fmt: skip

    for e in np.argsort(dist, kind="stable").tolist():
        if dist[e] > cfg.merge_color:
            break
        ra, rb = _find(parent, int(rag[e, 0])), _find(parent, int(rag[e, 1]))
        if ra == rb:
            continue
        ma, mb = cs[ra] / max(asum[ra], 1e-12), cs[rb] / max(asum[rb], 1e-12)
        if float(np.linalg.norm(ma - mb)) / np.sqrt(3.0) > cfg.merge_color:
            continue
        if cfg.support and (rests_on(ra, rb) or rests_on(rb, ra)):
            continue
        parent[rb] = ra
        lo[ra] = np.minimum(lo[ra], lo[rb])
        hi[ra] = np.maximum(hi[ra], hi[rb])
        asum[ra] += asum[rb]
        cs[ra] = cs[ra] + cs[rb]
    obj = np.array([_find(parent, i) for i in range(n)], np.int64)
    # size: small objects join the neighbour with the longest shared boundary, smallest first
    while True:
        lab = np.where(sel, obj[np.maximum(seg, 0)], -1)
        oid, inv = np.unique(lab[sel], return_inverse=True)
        oarea = np.bincount(inv, weights=g.areas[sel])
        small = oarea < cfg.min_object_area
        if not small.any():
            break
        pairs, cnt = _boundaries(lab, g.pairs)
        best: dict[int, tuple[int, int]] = {}
        for (a, b), c in zip(pairs.tolist(), cnt.tolist(), strict=True):
            for x, y in ((a, b), (b, a)):
                if c > best.get(x, (0, -1))[0]:
                    best[x] = (c, y)
        moved = False
        for i in np.flatnonzero(small)[np.argsort(oarea[small], kind="stable")]:
            o = int(oid[i])
            if o in best and _find(parent, o) == o:
                tgt = _find(parent, best[o][1])
                if tgt != o:
                    parent[o] = tgt
                    moved = True
        obj = np.array([_find(parent, int(x)) for x in obj], np.int64)
        if not moved:
            lab_small = set(oid[small].tolist())
            drop = np.isin(obj, list(lab_small))
            obj = np.where(drop, -1, obj)
            break
    lab = np.where(sel, obj[np.maximum(seg, 0)], -1)
    good = lab >= 0
    out = np.full(len(seg), -1, np.int64)
    if good.any():
        _, first, inv = np.unique(lab[good], return_index=True, return_inverse=True)
        out[good] = np.argsort(np.argsort(first))[inv]
    return out


def segment_mesh(g: FaceGraph, voxel: float, cfg: SegmentConfig | None = None) -> Segmentation:
    """Instances of a fused mesh (see the module docstring).

    Args:
        g: the mesh's face graph (metres, y up).
        voxel: the map's voxel edge in metres.
        cfg: settings.

    Returns:
        :class:`Segmentation`: structural planes get ids 1..P (floors, ceilings, walls), objects
        P+1.. in order of their first face.
    """
    cfg = cfg or SegmentConfig()
    planes = structural_planes(g, voxel, cfg.planes)
    face_instance = np.zeros(len(g.faces), np.int32)
    categories: dict[int, str] = {}
    for i, p in enumerate(planes, start=1):
        face_instance[p.faces] = i
        categories[i] = p.kind
    free = face_instance == 0
    keep = free[g.pairs[:, 0]] & free[g.pairs[:, 1]]
    idx = np.flatnonzero(free)
    local = np.full(len(g.faces), -1, np.int64)
    local[idx] = np.arange(len(idx))
    pairs = local[g.pairs[keep]]
    w = edge_weights(g, cfg.color_weight)[keep]
    seg = np.full(len(g.faces), -1, np.int64)
    if len(idx):
        seg[idx] = felzenszwalb(len(idx), pairs, w, cfg.k, cfg.min_segment_faces)
    n_seg = int(seg.max()) + 1 if len(idx) else 0
    obj = merge_objects(g, seg, cfg)
    base = len(planes)
    has = obj >= 0
    face_instance[has] = (obj[has] + base + 1).astype(np.int32)
    for j in range(int(obj.max()) + 1 if has.any() else 0):
        categories[base + 1 + j] = "object"
    log.info("%d planes, %d segments, %d objects", len(planes), n_seg, len(categories) - base)
    return Segmentation(face_instance, categories, n_seg, planes)


__all__ = [
    "Segmentation",
    "SegmentConfig",
    "edge_weights",
    "felzenszwalb",
    "merge_objects",
    "segment_mesh",
]

"""ScanNet scans → a SimView scene in the HM3D layout.

Reads the three annotation files of one ScanNet v2 scan directory (reference: the ScanNet
repository's README "Data Organization", and its ``BenchmarkScripts`` readers):

- ``<scan>_vh_clean_2.ply``: the cleaned, decimated mesh the annotations refer to; vertex
  ``x y z`` (metres, **z up**) and ``red green blue`` (``alpha`` ignored), faces ``vertex_indices``.
  Binary or ASCII PLY.
- ``<scan>_vh_clean_2.0.010000.segs.json``: ``segIndices``, one over-segment id per vertex.
- ``<scan>.aggregation.json``: ``segGroups``, each with ``objectId`` (0-based), ``label`` (raw
  ScanNet category) and ``segments`` (over-segment ids).

Axes: ScanNet is right-handed with z up; SimView is right-handed with y up. Points map by the
rotation :data:`SCANNET_TO_SIMVIEW` (−90° about x): ``(x, y, z) → (x, z, −y)``.
Instance ids are ``objectId + 1`` (0 = unannotated); a face takes the id that at least two of its
vertices carry (else its first vertex's).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from simview import validate
from simview.errors import SimViewError
from simview.scene.builder import instance_color
from simview.scene.hm3d_io import write_scene
from simview.scene.types import Instance, Material, Scene, instance_geometry

log = logging.getLogger(__name__)

#: ScanNet (z up) → SimView (y up): p_simview = SCANNET_TO_SIMVIEW @ p_scannet. det = +1.
SCANNET_TO_SIMVIEW = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

#: ScanNet raw labels (lower-case) → SimView categories: the six goal categories and structure.
SCANNET_CATEGORIES: dict[str, str] = {
    # goal categories
    "chair": "chair",
    "office chair": "chair",
    "armchair": "chair",
    "desk chair": "chair",
    "dining chair": "chair",
    "rocking chair": "chair",
    "folding chair": "chair",
    "bed": "bed",
    "bunk bed": "bed",
    "loft bed": "bed",
    "sofa": "couch",
    "couch": "couch",
    "sofa bed": "couch",
    "sectional sofa": "couch",
    "tv": "tv",
    "television": "tv",
    "tv monitor": "tv",
    "monitor": "tv",
    "computer monitor": "tv",
    "toilet": "toilet",
    "plant": "plant",
    "plants": "plant",
    "potted plant": "plant",
    # structure
    "wall": "wall",
    "walls": "wall",
    "floor": "floor",
    "floors": "floor",
    "ceiling": "ceiling",
    "door": "door",
    "doors": "door",
}


def map_label(label: str) -> str:
    """Category of a ScanNet raw label (goal categories and structure mapped; others kept)."""
    key = " ".join(label.strip().lower().replace("_", " ").split())
    return SCANNET_CATEGORIES.get(key, key or "unknown")


def _read_json(path: Path, what: str) -> Any:
    if not path.is_file():
        raise SimViewError(f"{path}: {what} not found")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as e:
        raise SimViewError(f"{path}: not valid JSON ({e})") from None


def find_scan(src_dir: Path) -> str:
    """The scan id of a ScanNet scan directory (from its ``*_vh_clean_2.ply``)."""
    if not src_dir.is_dir():
        raise SimViewError(f"{src_dir}: ScanNet scan directory not found")
    plys = sorted(p.name[: -len("_vh_clean_2.ply")] for p in src_dir.glob("*_vh_clean_2.ply"))
    if not plys:
        raise SimViewError(
            f"{src_dir}: no <scan>_vh_clean_2.ply; pass a ScanNet scans/<scan> directory"
        )
    if src_dir.name in plys:
        return src_dir.name
    if len(plys) > 1:
        raise SimViewError(f"{src_dir}: several scans ({', '.join(plys)}); pass scan=")
    return plys[0]


def read_scannet(src_dir: str | Path, scan: str | None = None) -> Scene:
    """Read one ScanNet scan into a :class:`~simview.scene.types.Scene` (converted to y up).

    Args:
        src_dir: the scan directory (``scans/sceneXXXX_YY``).
        scan: scan id; default: the directory name, or the only ``*_vh_clean_2.ply`` in it.

    Returns:
        Scene named after the scan: vertices (V, 3) float32 metres y up, ScanNet's vertex colours,
        one untextured material, face instance ids ``objectId + 1``, instance categories from
        :func:`map_label`, region 0 (a scan is one space).

    Raises:
        SimViewError: a missing or malformed file, ``segIndices`` not one per vertex, or a
            ``segGroups`` record whose segments are not in the segs file (names file and record).
    """
    src = Path(src_dir)
    scan = scan or find_scan(src)
    ply = src / f"{scan}_vh_clean_2.ply"
    segs_path = src / f"{scan}_vh_clean_2.0.010000.segs.json"
    agg_path = src / f"{scan}.aggregation.json"
    if not ply.is_file():
        raise SimViewError(f"{ply}: mesh not found")
    try:
        mesh: Any = trimesh.load(ply, process=False, force="mesh")
    except Exception as e:  # trimesh raises many types on a bad file
        raise SimViewError(f"{ply}: cannot read the PLY mesh ({e})") from None
    verts = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    if len(verts) == 0 or len(faces) == 0:
        raise SimViewError(f"{ply}: mesh has no vertices or no faces")
    if not np.all(np.isfinite(verts)):
        raise SimViewError(f"{ply}: vertex {int(np.argmin(np.isfinite(verts).all(1)))} is NaN/inf")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise SimViewError(f"{ply}: faces must be triangles, got shape {faces.shape}")
    bad_face = (faces < 0).any(1) | (faces >= len(verts)).any(1)
    if bad_face.any():
        i = int(np.argmax(bad_face))
        raise SimViewError(
            f"{ply}: face {i} has vertex indices {faces[i].tolist()} outside 0..{len(verts) - 1}"
        )
    colors = None
    vc = getattr(mesh.visual, "vertex_colors", None)
    if getattr(mesh.visual, "kind", None) == "vertex" and vc is not None and len(vc) == len(verts):
        colors = np.asarray(vc, np.uint8)[:, :3].copy()
    else:
        log.warning("%s: no vertex colours; the scene will be grey", ply)

    segs = _read_json(segs_path, "over-segmentation file")
    if not isinstance(segs, dict) or "segIndices" not in segs:
        raise SimViewError(f"{segs_path}: no 'segIndices'")
    seg_idx = validate.int_array(segs["segIndices"], f"{segs_path}: segIndices")
    if seg_idx.shape != (len(verts),):
        raise SimViewError(
            f"{segs_path}: segIndices has {seg_idx.size} entries but {ply.name} has {len(verts)} "
            "vertices; use the segs file of the same mesh (_vh_clean_2.0.010000.segs.json)"
        )
    agg = _read_json(agg_path, "aggregation file")
    if not isinstance(agg, dict) or not isinstance(agg.get("segGroups"), list):
        raise SimViewError(f"{agg_path}: no 'segGroups' list")

    seg_ids, seg_inverse = np.unique(seg_idx, return_inverse=True)
    seg_to_inst = np.zeros(len(seg_ids), np.int32)
    labels: dict[int, str] = {}
    for gi, g in enumerate(agg["segGroups"]):
        where = f"{agg_path}: segGroups[{gi}]"
        if not isinstance(g, dict) or any(k not in g for k in ("objectId", "label", "segments")):
            raise SimViewError(f"{where} needs objectId, label and segments")
        # instance ids are int32 in the scene: objectId + 1 must fit
        oid = validate.integer(
            g["objectId"], f"{where}: objectId", min_value=0, max_value=2**31 - 2
        )
        if not isinstance(g["label"], str):
            raise SimViewError(f"{where}: label must be a string, got {g['label']!r}")
        label = g["label"]
        where = f"{where} (objectId {oid}, {label!r})"
        segments = validate.int_array(g["segments"], f"{where}: segments")
        iid = oid + 1
        if iid in labels:
            raise SimViewError(f"{where}: objectId {oid} appears twice")
        pos = np.searchsorted(seg_ids, segments)
        ok = (pos < len(seg_ids)) & (seg_ids[np.minimum(pos, len(seg_ids) - 1)] == segments)
        if not ok.all():
            missing = segments[~ok][:5].tolist()
            raise SimViewError(
                f"{where}: segments {missing} are not in {segs_path.name}; the aggregation and "
                "segs files must come from the same scan and mesh"
            )
        if (seg_to_inst[pos] != 0).any():
            log.warning("%s: shares segments with another object; the later group wins", where)
        seg_to_inst[pos] = iid
        labels[iid] = label

    vert_inst = seg_to_inst[seg_inverse]
    a, b, c = (vert_inst[faces[:, k]] for k in range(3))
    face_inst = np.where((a == b) | (a == c), a, np.where(b == c, b, a)).astype(np.int32)

    verts_y_up = (verts @ SCANNET_TO_SIMVIEW.T).astype(np.float32)
    faces32 = faces.astype(np.int32)
    geo = instance_geometry(verts_y_up, faces32, face_inst)
    instances: dict[int, Instance] = {}
    for iid, label in sorted(labels.items()):
        if iid not in geo:
            log.warning("%s: objectId %d (%r) has no faces; dropped", agg_path, iid - 1, label)
            continue
        lo, hi, cen = geo[iid]
        instances[iid] = Instance(
            id=iid,
            category=map_label(label),
            region=0,
            color=instance_color(iid),
            bounds_min=(float(lo[0]), float(lo[1]), float(lo[2])),
            bounds_max=(float(hi[0]), float(hi[1]), float(hi[2])),
            centroid=(float(cen[0]), float(cen[1]), float(cen[2])),
        )
    face_inst[~np.isin(face_inst, list(instances))] = 0
    return Scene(
        name=scan,
        vertices=verts_y_up,
        faces=faces32,
        face_instance=face_inst,
        instances=instances,
        face_material=np.zeros(len(faces32), np.int32),
        materials=[Material(np.array([128, 128, 128], np.uint8), name="scannet")],
        uvs=None,
        vertex_colors=colors,
        meta={"source": "scannet", "scan": scan, "axes": "scannet z-up → y-up (x, z, -y)"},
    )


def import_scannet(src_dir: str | Path, out_dir: str | Path, *, scan: str | None = None) -> Path:
    """Convert one ScanNet scan to a scene directory in the HM3D layout.

    Args:
        src_dir: the ScanNet scan directory (``scans/sceneXXXX_YY``).
        out_dir: where ``<scan>.glb``, ``<scan>.semantic.glb`` and ``<scan>.semantic.txt`` go.
        scan: scan id when ``src_dir`` holds several.

    Returns:
        ``out_dir`` (what :func:`simview.scene.hm3d_io.load_scene` reads back).
    """
    scene = read_scannet(src_dir, scan)
    log.info(
        "ScanNet %s: %d vertices, %d faces, %d instances",
        scene.name,
        len(scene.vertices),
        len(scene.faces),
        len(scene.instances),
    )
    return Path(write_scene(scene, Path(out_dir)))


__all__ = [
    "SCANNET_CATEGORIES",
    "SCANNET_TO_SIMVIEW",
    "import_scannet",
    "map_label",
    "read_scannet",
]

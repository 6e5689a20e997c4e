"""``simview map``: posed RGB-D frames → a class-agnostic instance map in the HM3D layout.

Fuse (:mod:`simview.mapping.fusion`), segment (:mod:`simview.mapping.segment`), and write with
the scene writers (:func:`simview.scene.hm3d_io.write_scene`): ``NAME.glb`` (vertex colours),
``NAME.semantic.glb``, ``NAME.semantic.txt`` with categories ``floor``, ``ceiling``, ``wall`` and
``object`` (region −1), and ``map.json`` (settings, counts, timings). Every later stage
(``observe-frames``, ``register``, ``finetune``, ``query``) reads it as any scene.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simview.errors import SimViewError
from simview.io import StagedDir, write_json
from simview.mapping.fusion import FusedMesh, FusionConfig, fuse_frames
from simview.mapping.graph import FaceGraph
from simview.mapping.segment import Segmentation, SegmentConfig, segment_mesh
from simview.scene.builder import instance_color
from simview.scene.hm3d_io import write_scene
from simview.scene.types import Instance, Material, Scene, instance_geometry

log = logging.getLogger(__name__)

#: The summary file of a built map (its marker for ``--overwrite``).
MAP_JSON = "map.json"


@dataclass(frozen=True)
class MapConfig:
    """Settings of :func:`build_map`.

    Attributes:
        fusion: TSDF fusion settings (voxel, depth range, keyframes, frame conventions).
        segment: segmentation settings.
        name: scene name (file stem); default the frames directory's name.
    """

    fusion: FusionConfig = field(default_factory=FusionConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    name: str | None = None


@dataclass(frozen=True)
class MapResult:
    """What :func:`build_map` produced.

    Attributes:
        out_dir: the scene directory.
        scene: the built scene.
        summary: the ``map.json`` document.
    """

    out_dir: Path
    scene: Scene
    summary: dict[str, object]

    def line(self) -> str:
        """One-line human summary."""
        s = self.summary
        c = s["instances_per_category"]
        assert isinstance(c, dict)
        return (
            f"fused {s['frames_fused']} of {s['frames']} frames ({s['fusion_frames_per_s']} "
            f"frames/s), {s['triangles']} triangles; {c.get('object', 0)} objects, "
            f"{c.get('floor', 0)} floors, {c.get('wall', 0)} walls, {c.get('ceiling', 0)} "
            f"ceilings in {s['segment_seconds']} s -> {self.out_dir}"
        )


def scene_of(name: str, mesh: FusedMesh, seg: Segmentation) -> Scene:
    """The built map as a :class:`~simview.scene.types.Scene` (vertex colours, one material)."""
    verts = mesh.vertices.astype(np.float32)
    faces = mesh.faces.astype(np.int32)
    geo = instance_geometry(verts, faces, seg.face_instance)
    instances = {}
    for iid, cat in sorted(seg.categories.items()):
        if iid not in geo:
            continue
        lo, hi, cen = geo[iid]
        instances[iid] = Instance(
            id=iid, category=cat, region=-1, color=instance_color(iid),
            bounds_min=(float(lo[0]), float(lo[1]), float(lo[2])),
            bounds_max=(float(hi[0]), float(hi[1]), float(hi[2])),
            centroid=(float(cen[0]), float(cen[1]), float(cen[2])),
        )  # fmt: skip
    fi = np.where(np.isin(seg.face_instance, list(instances)), seg.face_instance, 0)
    return Scene(
        name=name,
        vertices=verts,
        faces=faces,
        face_instance=fi.astype(np.int32),
        instances=instances,
        face_material=np.zeros(len(faces), np.int32),
        materials=[Material(np.array([128, 128, 128], np.uint8), name="fused")],
        vertex_colors=mesh.colors,
        meta={"source": "simview map"},
    )


def segment_fused(mesh: FusedMesh, voxel: float, cfg: SegmentConfig) -> tuple[Segmentation, float]:
    """Segment a fused mesh; returns the segmentation and its wall time in seconds."""
    t0 = time.perf_counter()
    g = FaceGraph.build(mesh.vertices, mesh.faces, mesh.colors)
    seg = segment_mesh(g, voxel, cfg)
    return seg, time.perf_counter() - t0


def build_map(
    frames_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    cfg: MapConfig | None = None,
    *,
    overwrite: bool = False,
) -> MapResult:
    """Fuse, segment and write the instance map of a frames directory.

    Args:
        frames_dir: posed RGB-D frames (see :mod:`simview.mapping.fusion`).
        out_dir: the scene directory to write (empty unless ``overwrite``).
        cfg: settings.
        overwrite: replace a previous built map there.

    Returns:
        :class:`MapResult`.

    Raises:
        SimViewError: bad frames (see :func:`~simview.mapping.fusion.fuse_frames`), an empty
            reconstruction or one without any object, or a bad output directory.
    """
    cfg = cfg or MapConfig()
    t0 = time.perf_counter()
    root = Path(frames_dir)
    name = cfg.name or root.resolve().name or "map"
    # fail fast on the output before the long fusion (the run is staged beside it)
    stage = StagedDir(
        out_dir, overwrite=overwrite, marker=MAP_JSON,
        owned=(MAP_JSON, "*.glb", "*.semantic.txt", "ATTRIBUTION.txt"), what="map directory",
    )  # fmt: skip
    stage._check()
    mesh = fuse_frames(root, cfg.fusion)
    seg, t_seg = segment_fused(mesh, cfg.fusion.voxel, cfg.segment)
    scene = scene_of(name, mesh, seg)
    counts: dict[str, int] = {}
    for ins in scene.instances.values():
        counts[ins.category] = counts.get(ins.category, 0) + 1
    if not counts.get("object"):
        raise SimViewError(
            f"{root}: the fused map of {mesh.frames} frames holds no object apart from floors, "
            "walls and ceilings; record frames that see the furniture"
        )
    summary: dict[str, object] = {
        "name": name,
        "frames_dir": str(root.resolve()),
        "frames": mesh.frames_given,
        "frames_fused": mesh.frames,
        "vertices": int(len(scene.vertices)),
        "triangles": int(len(scene.faces)),
        "instances_per_category": dict(sorted(counts.items())),
        "segments": seg.segments,
        "fusion_seconds": round(mesh.seconds, 3),
        "fusion_frames_per_s": round(mesh.frames_per_s, 3),
        "extract_seconds": round(mesh.extract_seconds, 3),
        "segment_seconds": round(t_seg, 3),
        "seconds": round(time.perf_counter() - t0, 3),
        "config": dataclasses.asdict(cfg),
    }
    with stage as tmp:
        write_scene(scene, tmp)
        write_json(tmp / MAP_JSON, summary)
    log.info("built map %s: %s", name, counts)
    return MapResult(Path(out_dir), scene, summary)


__all__ = ["MAP_JSON", "MapConfig", "MapResult", "build_map", "scene_of", "segment_fused"]

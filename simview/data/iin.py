"""habitat InstanceImageNav episode files → a SimView query directory.

The episode files are habitat-lab's ``InstanceImageNav-v1`` dataset (HM3D InstanceImageNav v1,
v2 and v3 share it): gzipped JSON with ``episodes`` and a ``goals`` dict keyed
``"{scene}_{object_id}"`` (``scene`` = scene file name without ``.basis.glb``). Each goal holds
``object_id`` (the ``.semantic.txt`` id of the instance), ``object_category``, ``position``,
``view_points`` and ``image_goals``: camera parameters ``position`` (x, y, z metres, y up),
``rotation`` (quaternion x, y, z, w, camera to world, camera looking along -z), ``hfov`` (degrees)
and ``image_dimensions`` (habitat-sim sensor resolution, **height then width**). Reference:
habitat-lab ``habitat/tasks/nav/instance_image_nav_task.py`` (``InstanceImageParameters``,
``InstanceImageGoal``, ``InstanceImageGoalSensor``) and
``habitat/datasets/image_nav/instance_image_nav_dataset.py``. See ``docs/data.md``.

Every image goal of the scene is re-rendered with our ray tracer at its pose, FOV and size, and
cropped exactly like ``simview queries`` crops (mask → box → square black-padded crop).
"""

from __future__ import annotations

import gzip
import json
import logging
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from simview import validate
from simview.errors import SimViewError
from simview.observe.crops import CropConfig, crop_square, detect
from simview.observe.queries import subscene
from simview.observe.table import ObservationRecord, ObservationWriter, instances_json, write_json
from simview.render import Camera, Pose, Renderer
from simview.scene.hm3d_io import load_scene
from simview.scene.types import Scene

log = logging.getLogger(__name__)

#: InstanceImageNav / HM3D category names → SimView's (the six goal categories).
IIN_CATEGORIES: dict[str, str] = {
    "chair": "chair",
    "bed": "bed",
    "toilet": "toilet",
    "sofa": "couch",
    "couch": "couch",
    "tv_monitor": "tv",
    "tv monitor": "tv",
    "tv": "tv",
    "television": "tv",
    "plant": "plant",
    "potted plant": "plant",
    "potted_plant": "plant",
}


def map_category(name: str) -> str:
    """SimView category of an InstanceImageNav / HM3D category name (others kept, lower-case)."""
    key = name.strip().lower()
    return IIN_CATEGORIES.get(key, IIN_CATEGORIES.get(key.replace("_", " "), key))


@dataclass(frozen=True)
class ImageGoal:
    """Camera parameters of one InstanceImageNav goal image.

    Attributes:
        position: (x, y, z) camera centre in metres, y up.
        rotation: unit quaternion (x, y, z, w), camera to world; the camera looks along -z.
        hfov: horizontal field of view in degrees.
        width: image width in pixels.
        height: image height in pixels.
        object_coverage: fraction of the object in view as stored in the file (None if absent).
        frame_coverage: fraction of the frame covered by the object (None if absent).
    """

    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float]
    hfov: float
    width: int
    height: int
    object_coverage: float | None = None
    frame_coverage: float | None = None


@dataclass(frozen=True)
class IINGoal:
    """One InstanceImageNav goal object with its goal images.

    Attributes:
        key: the ``goals`` key, ``"{scene}_{object_id}"``.
        scene: scene name (key without the object id).
        object_id: instance id in the scene's ``.semantic.txt``.
        category: the file's ``object_category`` mapped to SimView's names.
        raw_category: the file's ``object_category`` as written.
        position: (3,) object position in metres.
        n_view_points: number of ``view_points`` (navigable success positions).
        image_goals: the goal cameras.
    """

    key: str
    scene: str
    object_id: int
    category: str
    raw_category: str
    position: tuple[float, float, float]
    n_view_points: int
    image_goals: tuple[ImageGoal, ...]


#: Largest episode file we read, after gunzip (habitat content files are a few MB to ~100 MB).
MAX_EPISODE_BYTES = 1 << 30


def _load_json(path: Path) -> Any:
    """JSON from ``path``, gunzipped when it starts with the gzip magic bytes.

    Raises:
        SimViewError: a missing, unreadable, truncated or not-JSON file, or one over
            :data:`MAX_EPISODE_BYTES` once unzipped.
    """
    if not path.is_file():
        raise SimViewError(f"{path}: episode file not found")
    try:
        with path.open("rb") as f:
            gz = f.read(2) == b"\x1f\x8b"
        with gzip.open(path, "rb") if gz else path.open("rb") as f:
            raw = f.read(MAX_EPISODE_BYTES + 1)
    except (OSError, EOFError, zlib.error) as e:
        raise SimViewError(f"{path}: truncated or unreadable episode file ({e})") from None
    if len(raw) > MAX_EPISODE_BYTES:
        raise SimViewError(f"{path}: episode file is over {MAX_EPISODE_BYTES >> 20} MiB unzipped")
    try:
        return json.loads(raw.decode("utf-8"))
    except (ValueError, RecursionError) as e:
        raise SimViewError(f"{path}: not a (gzipped) JSON episode file ({e})") from None


def _optional_fraction(d: dict[str, Any], key: str, where: str) -> float | None:
    value = d.get(key)
    return None if value is None else validate.finite(value, f"{where}.{key}")


def _parse_image_goal(d: Any, where: str) -> ImageGoal:
    if not isinstance(d, dict):
        raise SimViewError(
            f"{where} must be an object with position/rotation/hfov/image_dimensions"
        )
    for k in ("position", "rotation", "hfov", "image_dimensions"):
        if k not in d:
            raise SimViewError(f"{where} has no {k!r} (habitat InstanceImageParameters)")
    pos = validate.vector(d["position"], 3, f"{where}.position")
    rot = validate.unit_quaternion(d["rotation"], f"{where}.rotation")
    hfov = validate.in_range(
        d["hfov"], f"{where}.hfov", 0.0, 180.0, lo_open=True, hi_open=True, unit="degrees"
    )
    dims = d["image_dimensions"]
    if not isinstance(dims, list) or len(dims) != 2:
        raise SimViewError(f"{where}.image_dimensions must be two whole numbers [H, W]")
    # habitat-sim's resolution is [height, width]
    w, h = validate.frame_size(dims[1], dims[0], f"{where}.image_dimensions [H, W]")
    return ImageGoal(
        position=(pos[0], pos[1], pos[2]),
        rotation=(rot[0], rot[1], rot[2], rot[3]),
        hfov=hfov,
        width=w,
        height=h,
        object_coverage=_optional_fraction(d, "object_coverage", where),
        frame_coverage=_optional_fraction(d, "frame_coverage", where),
    )


def read_iin_goals(path: str | Path) -> list[IINGoal]:
    """Read every goal of an InstanceImageNav episode file.

    Args:
        path: a habitat ``InstanceImageNav-v1`` content file (``.json.gz`` or ``.json``), e.g.
            ``instance_imagenav_hm3d_v3/val/content/TEEsavR23oF.json.gz``.

    Returns:
        The goals in file order.

    Raises:
        SimViewError: when the file is missing, is not JSON, has no ``goals`` (a split index file
            such as ``val.json.gz``), or a goal record is malformed (names the key).
    """
    path = Path(path)
    doc = _load_json(path)
    if not isinstance(doc, dict) or "goals" not in doc or not isinstance(doc["goals"], dict):
        raise SimViewError(
            f"{path}: no 'goals' object; pass a per-scene content file (content/*.json.gz)"
        )
    if not doc["goals"]:
        raise SimViewError(
            f"{path}: 'goals' is empty (a split index file?); pass a per-scene content file "
            "such as val/content/<scene>.json.gz"
        )
    goals: list[IINGoal] = []
    for key, g in doc["goals"].items():
        where = f"{path}: goal {key!r}"
        if not isinstance(g, dict):
            raise SimViewError(f"{where} is not an object")
        for k in ("object_id", "object_category", "position", "image_goals"):
            if k not in g:
                raise SimViewError(f"{where} has no {k!r} (habitat InstanceImageGoal)")
        oid = validate.integer(g["object_id"], f"{where}: object_id", min_value=1)
        scene, sep, suffix = str(key).rpartition("_")
        if not sep or suffix != str(oid):
            raise SimViewError(
                f"{where}: key must be '{{scene}}_{{object_id}}' with object_id {oid}"
            )
        pos = validate.vector(g["position"], 3, f"{where}.position")
        if not isinstance(g["image_goals"], list):
            raise SimViewError(f"{where}.image_goals must be a list")
        imgs = tuple(
            _parse_image_goal(d, f"{where}.image_goals[{i}]")
            for i, d in enumerate(g["image_goals"])
        )
        if not isinstance(g["object_category"], str):
            raise SimViewError(f"{where}.object_category must be a string")
        view_points = g.get("view_points")
        if view_points is not None and not isinstance(view_points, list):
            raise SimViewError(f"{where}.view_points must be a list")
        raw_cat = str(g["object_category"])
        goals.append(
            IINGoal(
                key=str(key),
                scene=scene,
                object_id=oid,
                category=map_category(raw_cat),
                raw_category=raw_cat,
                position=(pos[0], pos[1], pos[2]),
                n_view_points=len(view_points or []),
                image_goals=imgs,
            )
        )
    return goals


@dataclass(frozen=True)
class IINQueryConfig:
    """How InstanceImageNav goal images become query crops.

    Attributes:
        min_area: fewest visible object pixels for a goal image to give a query.
        up: up axis of the scene files (``"z"`` for real HM3D glbs, see
            :func:`simview.scene.hm3d_io.load_scene`); goal poses are in habitat's y-up frame.
        compress_level: PNG compression level.
    """

    min_area: int = 1
    up: Literal["y", "z"] = "y"
    compress_level: int = 1

    def __post_init__(self) -> None:
        """Reject impossible settings."""
        if self.min_area < 1:
            raise SimViewError(f"min_area must be >= 1 pixel, got {self.min_area}")
        if self.up not in ("y", "z"):
            raise SimViewError(f"up must be 'y' or 'z', got {self.up!r}")


def check_goals(goals: list[IINGoal], scene: Scene, path: Path) -> None:
    """Refuse goals for another scene or for an object the scene does not have.

    Raises:
        SimViewError: naming the file and the goal key.
    """
    for g in goals:
        if g.scene != scene.name:
            raise SimViewError(
                f"{path}: goal {g.key!r} is for scene {g.scene!r}, not {scene.name!r}; "
                f"pass the content file of scene {scene.name!r}"
            )
        if g.object_id not in scene.instances:
            raise SimViewError(
                f"{path}: goal {g.key!r}: object_id {g.object_id} is not an instance of "
                f"{scene.name}.semantic.txt; is this the matching HM3D scene version?"
            )


def queries_from_iin(
    scene_dir: str | Path,
    episodes_path: str | Path,
    out_dir: str | Path,
    cfg: IINQueryConfig | None = None,
    *,
    overwrite: bool = False,
) -> Path:
    """Render every InstanceImageNav goal image of one scene and write a query directory.

    Each goal image is ray-traced at its pose, HFOV and size; the goal's ``object_id`` pixels of
    the instance image give the tight box, cropped exactly like ``simview queries``
    (:func:`simview.observe.crops.square_box` + :func:`~simview.observe.crops.crop_square`:
    square, black outside the frame). ``visibility`` = visible object pixels / pixels of the
    object rendered alone with the same camera. Goal images in which our rendering shows fewer
    than ``cfg.min_area`` object pixels give no query and are listed in the summary.
    ``sources.json`` maps each ``query_id`` to its goal key and image index (the episodes'
    ``goal_object_id`` / ``goal_image_id``).

    Args:
        scene_dir: scene in the HM3D layout (what :func:`simview.scene.hm3d_io.load_scene` takes).
        episodes_path: per-scene ``InstanceImageNav-v1`` content file (``.json.gz``).
        out_dir: query directory (``queries.parquet``, ``images/``, ``crops/``, ``instances.json``,
            ``summary.json``; see ``docs/contracts.md``), empty unless ``overwrite``.
        cfg: options; defaults when None.
        overwrite: clear a previous run's outputs.

    Returns:
        ``out_dir``.

    Raises:
        SimViewError: goals for another scene, an ``object_id`` that is not in the scene, a
            malformed record (each names the file and the goal key).
    """
    cfg = cfg or IINQueryConfig()
    t0 = time.perf_counter()
    episodes_path = Path(episodes_path)
    goals = read_iin_goals(episodes_path)
    scene = load_scene(scene_dir, up=cfg.up)
    check_goals(goals, scene, episodes_path)
    writer = ObservationWriter(
        out_dir, queries=True, overwrite=overwrite, compress_level=cfg.compress_level
    )
    try:
        out = writer.dir
        renderer = Renderer(scene)
        cats = {i: ins.category for i, ins in scene.instances.items()}
        crops = CropConfig(skip_categories=(), min_area=cfg.min_area, min_side=1)
        skipped: list[dict[str, object]] = []
        mismatched: list[dict[str, object]] = []
        sources: list[dict[str, object]] = []
        alone: dict[int, Renderer] = {}
        frame_id = -1
        for g in goals:
            ours = scene.instances[g.object_id].category
            if ours != g.category:
                mismatched.append({"key": g.key, "file": g.raw_category, "scene": ours})
                log.warning(
                    "%s: goal %s is %r in the file but %r in the scene",
                    episodes_path,
                    g.key,
                    g.raw_category,
                    ours,
                )
            for gi, ig in enumerate(g.image_goals):
                frame_id += 1
                cam = Camera(ig.width, ig.height, ig.hfov)
                pose = Pose(ig.position, ig.rotation)
                frame = renderer.render(cam, pose)
                dets = detect(frame.instance, cats, crops, only=g.object_id)
                if not dets:
                    visible = int((frame.instance == g.object_id).sum())
                    skipped.append({"key": g.key, "image_goal": gi, "visible_px": visible})
                    continue
                d = dets[0]
                if g.object_id not in alone:
                    alone[g.object_id] = Renderer(subscene(scene, g.object_id), shading=False)
                n_alone = int((alone[g.object_id].render_ids(cam, pose) == g.object_id).sum())
                qid = len(writer.records)
                name = f"{qid:06d}_{g.object_id}"
                img_rel = writer.write_crop(name, frame.rgb, folder="images")
                crop_rel = writer.write_crop(name, crop_square(frame.rgb, d.square))
                writer.add(
                    ObservationRecord(
                        instance_id=g.object_id,
                        category=ours,
                        frame_id=frame_id,
                        point_id=-1,
                        position=ig.position,
                        rotation=ig.rotation,
                        hfov=ig.hfov,
                        width=ig.width,
                        height=ig.height,
                        bbox=d.bbox,
                        mask_area=d.mask_area,
                        truncated=d.truncated,
                        crop=crop_rel,
                        visibility=d.mask_area / max(n_alone, d.mask_area),
                        image=img_rel,
                    )
                )
                sources.append({"query_id": qid, "goal_key": g.key, "goal_image_id": gi})
        if not writer.records:
            raise SimViewError(
                f"{episodes_path}: no goal object is visible in any of its goal images rendered in "
                f"{scene.name!r}; is the scene's up axis right (real HM3D glbs need up='z')?"
            )
        n_images = sum(len(g.image_goals) for g in goals)
        per_instance: dict[str, int] = {}
        for r in writer.records:
            per_instance[str(r.instance_id)] = per_instance.get(str(r.instance_id), 0) + 1
        summary: dict[str, object] = {
            "source": "instance_imagenav",
            "episodes": str(episodes_path.resolve()),
            "scene": scene.name,
            "scene_dir": str(Path(scene_dir).resolve()),
            "goals": len(goals),
            "image_goals": n_images,
            "queries": len(writer.records),
            "queries_per_instance": per_instance,
            "skipped_not_visible": skipped,
            "category_mismatches": mismatched,
            "seconds": round(time.perf_counter() - t0, 3),
            "config": asdict(cfg),
        }
        write_json(out / "sources.json", sources)
        writer.finish(instances=instances_json(scene, scene_dir), summary=summary)
    except BaseException:
        writer.abort()
        raise
    log.info(
        "%d InstanceImageNav queries from %d goal images -> %s",
        len(writer.records),
        n_images,
        writer.dir,
    )
    return writer.dir


__all__ = [
    "IIN_CATEGORIES",
    "IINGoal",
    "IINQueryConfig",
    "check_goals",
    "ImageGoal",
    "map_category",
    "queries_from_iin",
    "read_iin_goals",
]

"""Recorded robot frames + a labelled map → a SimView observation directory.

A frames directory holds:

- ``rgb/*.png|jpg``: the recorded colour images (sorted by file name).
- ``poses.txt`` (TUM RGB-D format: one ``timestamp tx ty tz qx qy qz qw`` line per pose, ``#``
  comments; camera to world) or ``poses.json`` (a list of 4x4 camera-to-world matrices in image
  order, or an object mapping image file names / stems to 4x4 matrices).
- ``intrinsics.json``: ``fx``, ``fy``, ``cx``, ``cy`` (pixels, OpenCV convention: the centre of
  pixel (0, 0) is (0, 0)), ``width``, ``height``.
- optional ``depth/``: 16-bit PNGs with the same stems as the RGB images (``depth_scale`` units per
  metre, 1000 = millimetres; 0 = no reading).

Poses follow ``convention``: ``"opencv"`` (default; TUM, ScanNet, ROS optical frames: camera looks
along +z, x right, y down) or ``"opengl"`` (habitat / SimView: looks along −z, y up); an OpenCV
rotation becomes ours by ``R_ours = R_cv @ diag(1, −1, −1)``. ``world`` says which way is up in the
poses' world frame: ``"yup"`` (the scene's own frame) or ``"zup"`` (e.g. ScanNet poses; converted
with :data:`simview.data.scannet.SCANNET_TO_SIMVIEW`, the same matrix the ScanNet import uses).

Masks come from ray-casting the labelled scene at each recorded pose with the full intrinsic
matrix K (one ray per pixel centre), or from given 16-bit instance-id PNGs. With ``depth/``, mask
pixels whose ray-cast z-depth differs from the sensor's by more than ``depth_tolerance`` metres
are dropped (the map is wrong or something moved there).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from simview import validate
from simview.data.scannet import SCANNET_TO_SIMVIEW
from simview.errors import SimViewError
from simview.images import image_size, open_rgb, open_single_channel
from simview.observe.crops import CropConfig, crop_square, detect
from simview.observe.table import ObservationRecord, ObservationWriter, instances_json, write_json
from simview.render import Renderer, matrix_to_quat
from simview.scene.hm3d_io import load_scene

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: OpenCV camera axes (x right, y down, z forward) → SimView's (x right, y up, −z forward).
CV_TO_GL = np.diag([1.0, -1.0, -1.0])
#: Widest field of view intrinsics may give (W / 2fx and H / 2fy at most tan(89.5°)).
MAX_FOV_DEG = 179.0


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics (OpenCV pixel convention).

    Attributes:
        fx: focal length along x in pixels.
        fy: focal length along y in pixels.
        cx: principal point x in pixels (centre of pixel 0 is 0).
        cy: principal point y in pixels.
        width: image width in pixels.
        height: image height in pixels.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view in degrees (2·atan(W / 2fx))."""
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.fx)))

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Ray directions through every pixel centre, SimView camera frame (looks along −z).

        Returns:
            ((H*W, 3) float64 unit directions in row-major pixel order, (H*W,) float64 factor that
            turns distance along a ray into z-depth).
        """
        u = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        uu, vv = np.meshgrid(u, v)
        d = np.stack([uu, -vv, -np.ones_like(uu)], axis=-1).reshape(-1, 3)
        n = np.linalg.norm(d, axis=1)
        return d / n[:, None], 1.0 / n


@dataclass(frozen=True)
class FramePose:
    """One recorded frame.

    Attributes:
        index: frame index (position in the sorted ``rgb/`` listing).
        rgb: the colour image file.
        matrix: (4, 4) camera-to-world in SimView's convention (y up, camera looks along −z).
        record: where the pose came from (file and line / key), for error messages.
    """

    index: int
    rgb: Path
    matrix: np.ndarray
    record: str


@dataclass(frozen=True)
class FramesConfig:
    """Options of :func:`observe_frames`.

    Attributes:
        convention: camera axes of the poses, ``"opencv"`` or ``"opengl"``.
        world: up axis of the poses' world frame, ``"yup"`` or ``"zup"``.
        depth_tolerance: metres; mask pixels whose ray-cast depth differs more are dropped.
        depth_scale: sensor depth units per metre (1000 = mm, TUM RGB-D uses 5000).
        max_dt: seconds; TUM timestamps of image names must match a pose this closely when the
            pose and image counts differ.
        compress_level: PNG compression level of the crops.
        crops: crop filters, as for ``simview explore``.
    """

    convention: str = "opencv"
    world: str = "yup"
    depth_tolerance: float = 0.10
    depth_scale: float = 1000.0
    max_dt: float = 0.02
    compress_level: int = 1
    crops: CropConfig = field(default_factory=CropConfig)

    def __post_init__(self) -> None:
        """Reject impossible options."""
        if self.convention not in ("opencv", "opengl"):
            raise SimViewError(f"convention must be opencv or opengl, got {self.convention!r}")
        if self.world not in ("yup", "zup"):
            raise SimViewError(f"world must be yup or zup, got {self.world!r}")
        validate.positive(self.depth_tolerance, "depth tolerance (metres)")
        validate.positive(self.depth_scale, "depth scale (units per metre)")
        validate.positive(self.max_dt, "max_dt (seconds)")


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SimViewError(f"{path}: cannot read the {what} ({e})") from None


def read_intrinsics(path: Path) -> Intrinsics:
    """Read ``intrinsics.json`` (fx, fy, cx, cy, width, height).

    Raises:
        SimViewError: a missing or malformed file, a value that is not a finite number, a frame
            size over :func:`simview.validate.frame_size`'s limits, or focal lengths that give a
            field of view over :data:`MAX_FOV_DEG` (names the file and the key).
    """
    if not path.is_file():
        raise SimViewError(f"{path}: intrinsics file not found (fx, fy, cx, cy, width, height)")
    try:
        d = json.loads(_read_text(path, "intrinsics"))
    except (ValueError, RecursionError) as e:
        raise SimViewError(f"{path}: not valid JSON ({e})") from None
    keys = ("fx", "fy", "cx", "cy", "width", "height")
    if not isinstance(d, dict) or any(k not in d for k in keys):
        raise SimViewError(f"{path}: needs numbers fx, fy, cx, cy, width, height")
    w, h = validate.frame_size(d["width"], d["height"], f"{path}: width x height")
    fx, fy = (validate.positive(d[k], f"{path}: {k}") for k in ("fx", "fy"))
    limit = math.tan(math.radians(MAX_FOV_DEG / 2))
    if w / (2 * fx) > limit or h / (2 * fy) > limit:
        raise SimViewError(
            f"{path}: fx = {fx:g}, fy = {fy:g} give a field of view over {MAX_FOV_DEG:g} degrees "
            f"for {w}x{h} pixels; focal lengths are in pixels"
        )
    cx, cy = (validate.finite(d[k], f"{path}: {k}") for k in ("cx", "cy"))
    return Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy, width=w, height=h)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_tum_poses(path: Path) -> list[tuple[float, np.ndarray, str]]:
    """Poses of a TUM trajectory file.

    Returns:
        (timestamp seconds, (4, 4) camera-to-world as written, record name) per pose line.

    Raises:
        SimViewError: a line without 8 numbers or with a non-unit quaternion (names the line).
    """
    out: list[tuple[float, np.ndarray, str]] = []
    for ln, line in enumerate(_read_text(path, "TUM trajectory").splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        where = f"{path}:{ln}"
        try:
            vals = [float(v) for v in s.replace(",", " ").split()]
        except ValueError:
            vals = []
        if len(vals) != 8 or not all(math.isfinite(v) for v in vals):
            raise SimViewError(f"{where}: expected 'timestamp tx ty tz qx qy qz qw', got {s!r}")
        q = np.array(vals[4:8])
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > 1e-3:
            raise SimViewError(
                f"{where}: quaternion (qx qy qz qw) has norm {n:.4f}, not a rotation"
            )
        m = np.eye(4)
        m[:3, :3] = _quat_matrix(q / n)
        m[:3, 3] = vals[1:4]
        out.append((vals[0], m, where))
    if not out:
        raise SimViewError(f"{path}: no poses")
    return out


def _matrix(value: Any, where: str) -> np.ndarray:
    m = validate.number_array(value, f"{where}: 4x4 camera-to-world matrix")
    if m.shape != (4, 4):
        raise SimViewError(f"{where}: expected a 4x4 camera-to-world matrix, got shape {m.shape}")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
        raise SimViewError(f"{where}: last row of the 4x4 pose must be [0, 0, 0, 1]")
    validate.rotation_matrix(m[:3, :3], where)
    return m


def _to_simview(m: np.ndarray, cfg: FramesConfig) -> np.ndarray:
    out = m.copy()
    if cfg.convention == "opencv":
        out[:3, :3] = out[:3, :3] @ CV_TO_GL
    if cfg.world == "zup":
        out[:3, :3] = SCANNET_TO_SIMVIEW @ out[:3, :3]
        out[:3, 3] = SCANNET_TO_SIMVIEW @ out[:3, 3]
    return out


def list_images(folder: Path, what: str) -> list[Path]:
    """Sorted image files of a folder."""
    if not folder.is_dir():
        raise SimViewError(f"{folder}: {what} folder not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise SimViewError(f"{folder}: no .png/.jpg images")
    return files


def read_frames(frames_dir: str | Path, cfg: FramesConfig | None = None) -> list[FramePose]:
    """Pair the images of ``rgb/`` with their poses, converted to SimView's convention.

    Pairing: ``poses.json`` as a list, or ``poses.txt`` with as many poses as images, pairs in
    sorted image order; ``poses.json`` as an object pairs by file name or stem; a ``poses.txt`` with
    a different count pairs each image whose stem is a TUM timestamp with the nearest pose within
    ``cfg.max_dt`` seconds.
    """
    cfg = cfg or FramesConfig()
    root = Path(frames_dir)
    rgbs = list_images(root / "rgb", "rgb")
    txt, js = root / "poses.txt", root / "poses.json"
    pairs: list[tuple[np.ndarray, str]] = []
    if js.is_file():
        try:
            doc = json.loads(_read_text(js, "poses"))
        except (ValueError, RecursionError) as e:
            raise SimViewError(f"{js}: not valid JSON ({e})") from None
        if isinstance(doc, list):
            if len(doc) != len(rgbs):
                raise SimViewError(f"{js}: {len(doc)} poses for {len(rgbs)} images in rgb/")
            pairs = [
                (_matrix(m, f"{js}: pose [{i}]"), f"{js}: pose [{i}]") for i, m in enumerate(doc)
            ]
        elif isinstance(doc, dict):
            for p in rgbs:
                key = p.name if p.name in doc else p.stem
                if key not in doc:
                    raise SimViewError(
                        f"{js}: no pose for image {p.name!r} (key by file name or stem)"
                    )
                pairs.append((_matrix(doc[key], f"{js}: pose {key!r}"), f"{js}: pose {key!r}"))
        else:
            raise SimViewError(f"{js}: expected a list of 4x4 matrices or an object of them")
    elif txt.is_file():
        tum = read_tum_poses(txt)
        if len(tum) == len(rgbs):
            pairs = [(m, rec) for _, m, rec in tum]
        else:
            stamps = np.array([t for t, _, _ in tum])
            for p in rgbs:
                try:
                    ts = float(p.stem)
                except ValueError:
                    raise SimViewError(
                        f"{txt}: {len(tum)} poses for {len(rgbs)} images and image {p.name!r} is "
                        "not named by its timestamp; give one pose per image"
                    ) from None
                j = int(np.argmin(np.abs(stamps - ts)))
                if abs(stamps[j] - ts) > cfg.max_dt:
                    raise SimViewError(
                        f"{txt}: no pose within {cfg.max_dt} s of image {p.name!r} (timestamp {ts})"
                    )
                pairs.append((tum[j][1], tum[j][2]))
    else:
        raise SimViewError(f"{root}: no poses.txt (TUM) or poses.json (4x4 matrices)")
    frames = []
    for i, (p, (m, rec)) in enumerate(zip(rgbs, pairs, strict=True)):
        frames.append(FramePose(index=i, rgb=p, matrix=_to_simview(m, cfg), record=rec))
    return frames


def _load_rgb(path: Path, k: Intrinsics, record: str) -> np.ndarray:
    img = open_rgb(path, what="rgb frame", exif_transpose=False)
    if img.shape[:2] != (k.height, k.width):
        raise SimViewError(
            f"{path} (frame of {record}): image is {img.shape[1]}x{img.shape[0]} but "
            f"intrinsics.json says {k.width}x{k.height}"
        )
    return img


def _load_u16(path: Path, k: Intrinsics, what: str) -> np.ndarray:
    if not path.is_file():
        raise SimViewError(f"{path}: {what} image missing")
    arr = open_single_channel(path, what=f"{what} image")
    if arr.shape != (k.height, k.width):
        raise SimViewError(
            f"{path}: {what} image is {arr.shape[1]}x{arr.shape[0]} but intrinsics.json says "
            f"{k.width}x{k.height}"
        )
    return arr.astype(np.int64)


def _match_file(folder: Path, stem: str, what: str) -> Path:
    for suf in (".png", ".PNG"):
        p = folder / f"{stem}{suf}"
        if p.is_file():
            return p
    raise SimViewError(f"{folder}: no {what} image {stem}.png for rgb frame {stem!r}")


def check_inputs(
    frames: list[FramePose], k: Intrinsics, masks_dir: Path | None, depth_dir: Path | None
) -> None:
    """Check every image's size (and that depth / mask images exist) before anything is written.

    Raises:
        SimViewError: naming the first image whose size differs from the intrinsics, or that is
            missing, with its pose record.
    """
    for fr in frames:
        paths = [("rgb", fr.rgb)]
        if masks_dir is not None:
            paths.append(("mask", _match_file(masks_dir, fr.rgb.stem, "mask")))
        if depth_dir is not None:
            paths.append(("depth", _match_file(depth_dir, fr.rgb.stem, "depth")))
        for what, p in paths:
            w, h = image_size(p, what=f"{what} image")
            if (w, h) != (k.width, k.height):
                raise SimViewError(
                    f"{p} ({what} of the frame of {fr.record}): image is {w}x{h} but "
                    f"intrinsics.json says {k.width}x{k.height}"
                )


def cast_ids(renderer: Any, k: Intrinsics, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast instance ids and z-depth with the full intrinsic matrix.

    Args:
        renderer: a :class:`~simview.render.Renderer` of the labelled scene.
        k: intrinsics.
        matrix: (4, 4) camera-to-world, SimView convention.

    Returns:
        ((H, W) int32 instance ids (0 = background), (H, W) float32 z-depth in metres, inf where
        nothing was hit).
    """
    dirs, zfac = k.rays()
    world = dirs @ matrix[:3, :3].T
    hits = renderer.cast(matrix[:3, 3][None, :].astype(np.float32), world.astype(np.float32))
    ids = np.zeros(len(hits.face), np.int32)
    hit = hits.face >= 0
    ids[hit] = renderer.scene.face_instance[hits.face[hit]]
    depth = (hits.t.astype(np.float64) * zfac).astype(np.float32)
    return ids.reshape(k.height, k.width), depth.reshape(k.height, k.width)


def observe_frames(
    frames_dir: str | Path,
    scene_dir: str | Path,
    out_dir: str | Path,
    *,
    masks_dir: str | Path | None = None,
    cfg: FramesConfig | None = None,
    up: Literal["y", "z"] = "y",
    overwrite: bool = False,
) -> Path:
    """Crop every labelled object out of recorded frames (SimView §III-A-2 on real images).

    Per frame, the instance-id image (ray-cast or given) goes through the same filters and crop
    geometry as ``simview explore`` (:func:`simview.observe.crops.detect`, ``square_box``,
    ``crop_square``); the crops are cut from the recorded RGB image. ``sources.json`` maps each
    ``obs_id`` to its RGB file.

    Args:
        frames_dir: ``rgb/``, ``poses.txt`` or ``poses.json``, ``intrinsics.json``, optional
            ``depth/`` (see the module docstring).
        scene_dir: the labelled map (HM3D layout) the poses are expressed in.
        out_dir: observation directory (same layout as ``simview explore``'s), empty unless
            ``overwrite``.
        masks_dir: 16-bit instance-id PNGs named like the RGB images, used instead of ray casting.
        cfg: options; defaults when None.
        up: up axis of the scene files (see :func:`simview.scene.hm3d_io.load_scene`).
        overwrite: clear a previous run's outputs.

    Returns:
        ``out_dir``.

    Raises:
        SimViewError: a pose that is not a rotation, an image whose size differs from the
            intrinsics, a missing depth or mask image (each names the file and record).
    """
    cfg = cfg or FramesConfig()
    t0 = time.perf_counter()
    root = Path(frames_dir)
    k = read_intrinsics(root / "intrinsics.json")
    frames = read_frames(root, cfg)
    depth_dir = root / "depth"
    use_depth = depth_dir.is_dir() and masks_dir is None
    if depth_dir.is_dir() and masks_dir is not None:
        log.info("--masks given: depth/ is not used (it checks ray-cast masks only)")
    mdir = Path(masks_dir) if masks_dir is not None else None
    if mdir is not None and not mdir.is_dir():
        raise SimViewError(f"{mdir}: masks folder not found")
    check_inputs(frames, k, mdir, depth_dir if use_depth else None)
    scene = load_scene(scene_dir, up=up)
    renderer = Renderer(scene) if mdir is None else None
    cats = {i: ins.category for i, ins in scene.instances.items()}
    writer = ObservationWriter(out_dir, overwrite=overwrite, compress_level=cfg.compress_level)
    try:
        sources: list[dict[str, object]] = []
        dropped_depth = 0
        unknown_ids: set[int] = set()
        for fr in frames:
            rgb = _load_rgb(fr.rgb, k, fr.record)
            if mdir is not None:
                ids = _load_u16(_match_file(mdir, fr.rgb.stem, "mask"), k, "mask").astype(np.int32)
                unknown_ids.update(int(i) for i in np.unique(ids) if i > 0 and int(i) not in cats)
            else:
                assert renderer is not None
                ids, cast_depth = cast_ids(renderer, k, fr.matrix)
                if use_depth:
                    raw = _load_u16(_match_file(depth_dir, fr.rgb.stem, "depth"), k, "depth")
                    sensor = raw / cfg.depth_scale
                    bad = (
                        (raw > 0) & (ids > 0) & (np.abs(cast_depth - sensor) > cfg.depth_tolerance)
                    )
                    dropped_depth += int(bad.sum())
                    ids = np.where(bad, 0, ids)
            q = matrix_to_quat(fr.matrix[:3, :3])
            pos = fr.matrix[:3, 3]
            for det in detect(ids, cats, cfg.crops):
                rel = writer.write_crop(
                    f"{fr.index:06d}_{det.instance_id}", crop_square(rgb, det.square)
                )
                sources.append(
                    {"obs_id": len(writer.records), "rgb": str(fr.rgb.relative_to(root))}
                )
                writer.add(
                    ObservationRecord(
                        instance_id=det.instance_id,
                        category=det.category,
                        frame_id=fr.index,
                        point_id=-1,
                        position=(float(pos[0]), float(pos[1]), float(pos[2])),
                        rotation=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                        hfov=k.hfov_deg,
                        width=k.width,
                        height=k.height,
                        bbox=det.bbox,
                        mask_area=det.mask_area,
                        truncated=det.truncated,
                        crop=rel,
                    )
                )
        if unknown_ids:
            log.warning(
                "mask ids not in %s.semantic.txt were skipped: %s", scene.name, sorted(unknown_ids)
            )
        secs = time.perf_counter() - t0
        summary: dict[str, object] = {
            "source": "frames",
            "frames_dir": str(root.resolve()),
            "scene": scene.name,
            "scene_dir": str(Path(scene_dir).resolve()),
            "masks": "given" if mdir is not None else "ray-cast",
            "frames": len(frames),
            "crops": len(writer.records),
            "instances_seen": len({r.instance_id for r in writer.records}),
            "crops_per_category": dict(sorted(Counter(r.category for r in writer.records).items())),
            "depth_checked": use_depth,
            "pixels_dropped_by_depth": dropped_depth,
            "unknown_mask_ids": sorted(unknown_ids),
            "seconds": round(secs, 3),
            "frames_per_s": round(len(frames) / secs, 3) if secs > 0 else None,
            "config": asdict(cfg),
        }
        write_json(writer.dir / "sources.json", sources)
        writer.finish(instances=instances_json(scene, scene_dir), summary=summary)
    except BaseException:
        writer.abort()
        raise
    return writer.dir


__all__ = [
    "CV_TO_GL",
    "FramePose",
    "FramesConfig",
    "Intrinsics",
    "cast_ids",
    "observe_frames",
    "read_frames",
    "read_intrinsics",
    "read_tum_poses",
]

"""Finding the homes of an evaluation run and checking its report directory. No torch."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from simview.errors import SimViewError
from simview.io import prepare_out_dir

__all__ = ["HomeSource", "check_out_dir", "resolve_homes"]


@dataclass(frozen=True)
class HomeSource:
    """Where one home's data comes from.

    Attributes:
        name: home name (unique in the run).
        path: the directory given.
        scene_dir: HM3D-layout scene directory, or None when only observations are given.
        obs_dir: an existing observation directory to use as is, or None (explore).
        query_dir: an existing query directory to use as is, or None (render from the scene).
    """

    name: str
    path: Path
    scene_dir: Path | None
    obs_dir: Path | None
    query_dir: Path | None


def _is_scene_dir(p: Path) -> bool:
    return p.is_dir() and any(p.glob("*.semantic.txt"))


def _scene_dir_of(obs_dir: Path) -> Path | None:
    ij = obs_dir / "instances.json"
    if not ij.is_file():
        return None
    try:
        sd = json.loads(ij.read_text()).get("scene_dir")
    except ValueError:
        return None
    return Path(sd) if sd and _is_scene_dir(Path(sd)) else None


def resolve_homes(paths: Sequence[Path]) -> list[HomeSource]:
    """Classify each ``--homes`` directory as a scene directory or a work directory.

    A scene directory holds ``NAME.glb`` + ``NAME.semantic.glb`` + ``NAME.semantic.txt``. A work
    directory (e.g. ``REPORT_DIR/work/<home>`` of an earlier run) holds ``explore/`` (an
    observation directory) and ``queries/`` (a query directory); an observation directory itself
    is accepted when its ``instances.json`` names a scene to render queries from.

    Raises:
        SimViewError: a path that is neither, a home without queries and no scene to make them,
            or the same directory twice.
    """
    if not paths:
        raise SimViewError("no --homes given; pass scene or work directories")
    out: list[HomeSource] = []
    seen_paths: set[Path] = set()
    names: set[str] = set()
    for raw in paths:
        p = Path(raw).expanduser().resolve()
        if p in seen_paths:
            raise SimViewError(f"--homes lists {p} twice")
        seen_paths.add(p)
        if not p.is_dir():
            raise SimViewError(f"home {raw} is not a directory")
        if _is_scene_dir(p):
            src = HomeSource(p.name, p, p, None, None)
        else:
            obs = (
                p / "explore"
                if (p / "explore" / "observations.parquet").is_file()
                else (p if (p / "observations.parquet").is_file() else None)
            )
            if obs is None:
                raise SimViewError(
                    f"home {p} is neither a scene directory (NAME.glb + NAME.semantic.glb + "
                    "NAME.semantic.txt) nor a work directory (explore/ + queries/)"
                )
            q = p / "queries" if (p / "queries" / "queries.parquet").is_file() else None
            scene_dir = _scene_dir_of(obs)
            if q is None and scene_dir is None:
                raise SimViewError(
                    f"home {p} has no queries (no {p / 'queries' / 'queries.parquet'}) and no "
                    "scene to render them from; run `simview queries SCENE_DIR --out "
                    f"{p / 'queries'}` or pass the scene directory"
                )
            name = p.parent.name if obs == p and p.name == "explore" else p.name
            src = HomeSource(name, p, scene_dir, obs, q)
        base, k = src.name, 2
        while src.name in names:
            src = dataclasses.replace(src, name=f"{base}-{k}")
            k += 1
        names.add(src.name)
        out.append(src)
    return out


def check_out_dir(out_dir: Path, overwrite: bool) -> Path:
    """Refuse an existing, non-empty report directory unless ``overwrite``.

    With ``overwrite`` the report files are replaced and the up-to-date stages cached under
    ``out_dir/work`` are reused.
    """
    out = Path(out_dir).expanduser().resolve()
    return prepare_out_dir(out, overwrite=overwrite, what="report directory")

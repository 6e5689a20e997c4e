"""`simview query` on photos as people take them: another home's object, phone files."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from simview.cli.main import main
from simview.memory.files import CALIBRATION_FILE


def _crops(obs, per_instance=2):
    seen: dict[int, list] = {}
    for r in pq.read_table(obs / "observations.parquet").to_pylist():
        seen.setdefault(r["instance_id"], []).append(obs / r["crop"])
    return {i: c[:per_instance] for i, c in seen.items()}


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _other_home():
    """Another home: the same floor and wall, other objects (yellow couch, magenta tv, cyan
    table)."""
    from simview.scene.builder import MeshBuilder
    from simview.scene.types import Material

    b = MeshBuilder("other-home")
    grey = b.add_material(Material(np.array([128, 128, 128], np.uint8)))
    cols = [(230, 210, 30), (220, 40, 220), (30, 220, 220)]
    mats = [b.add_material(Material(np.array(c, np.uint8))) for c in cols]
    b.add_box((0, -0.05, 0), (8, 0.1, 8), b.add_instance("floor", region=0), grey)
    b.add_box((-1.0, 0.4, -2.0), (1.4, 0.8, 0.7), b.add_instance("couch", region=0), mats[0])
    b.add_box((0.8, 0.5, -2.2), (0.9, 0.6, 0.1), b.add_instance("tv", region=0), mats[1])
    b.add_box((1.8, 0.35, -1.5), (0.8, 0.7, 0.6), b.add_instance("table", region=1), mats[2])
    b.add_box((0, 1.5, -3.5), (8, 3.0, 0.1), b.add_instance("wall", region=0), grey)
    return b.build()


@pytest.fixture(scope="module")
def other_obs(tmp_path_factory):
    from simview.observe.crops import CropConfig
    from simview.observe.explore import ExploreConfig, explore
    from simview.observe.freespace import FreeSpaceConfig

    cfg = ExploreConfig(spacing=1.0, headings=4, width=96, height=72, workers=1, max_points=8,
                        free_space=FreeSpaceConfig(cell=0.1),
                        crops=CropConfig(min_area=40, min_side=6))  # fmt: skip
    root = tmp_path_factory.mktemp("other")
    return explore(_other_home(), root / "obs", cfg).out_dir


def test_another_homes_object_is_not_found_and_its_own_are(
    tiny_obs, other_obs, tmp_path, fake_models, capsys
):
    _, obs = tiny_obs
    mem = tmp_path / "mem"
    rc, out, err = _run(capsys, "register", obs, "--out", mem)
    assert rc == 0 and "calibrated: found at score >=" in out, err
    assert (mem / CALIBRATION_FILE).is_file()
    own = [c for cs in _crops(obs).values() for c in cs]
    other_objects = {i: cs for i, cs in _crops(other_obs).items() if i in (2, 3, 4)}
    other = [c for cs in other_objects.values() for c in cs]
    rc, out, err = _run(capsys, "query", mem, *own, *other, "--json", "--no-goal", "--crop", "full")
    assert rc == 0, err
    answers = [json.loads(line) for line in out.strip().splitlines()]
    for a in answers[: len(own)]:
        assert a["found"] is True and a["calibrated"] is True and a["confidence"] >= 0.5
    for a in answers[len(own) :]:
        assert a["found"] is False and a["confidence"] < 0.5, a["image"]
        assert len(a["ranking"]) >= 1  # the closest candidates are still listed
    rc, out, _ = _run(capsys, "query", mem, other[0], "--no-goal", "--crop", "full")
    assert "not in this home as far as I know — closest: instance" in out
    # an old memory without a calibration still answers, and says so
    (mem / CALIBRATION_FILE).unlink()
    rc, out, err = _run(capsys, "query", mem, other[0], "--json", "--no-goal")
    a = json.loads(out)
    assert rc == 0 and a["calibrated"] is False and a["confidence"] is None and a["found"] is True
    rc, out, err = _run(capsys, "calibrate", mem)
    assert rc == 0 and (mem / CALIBRATION_FILE).is_file() and "found at score >=" in out


def test_phone_files_are_handled(tiny_obs, tmp_path, fake_models, capsys):
    _, obs = tiny_obs
    mem = tmp_path / "mem"
    assert _run(capsys, "register", obs, "--out", mem)[0] == 0
    crop = next(iter(_crops(obs).values()))[0]
    rgb = np.asarray(Image.open(crop).convert("RGB"))
    big = np.kron(rgb, np.ones((4, 4, 1), np.uint8))  # a photo larger than a crop
    files = {}
    Image.fromarray(big).save(tmp_path / "plain.png")
    files["plain"] = tmp_path / "plain.png"
    exif = Image.Exif()
    exif[0x0112] = 6  # stored sideways: rotate 270 degrees to view
    Image.fromarray(np.rot90(big, 1).copy()).save(
        tmp_path / "rot.jpg", exif=exif.tobytes(), quality=95
    )
    files["exif"] = tmp_path / "rot.jpg"
    Image.fromarray(big).convert("L").save(tmp_path / "grey.png")
    files["grey"] = tmp_path / "grey.png"
    Image.fromarray(big).convert("CMYK").save(tmp_path / "cmyk.jpg")
    files["cmyk"] = tmp_path / "cmyk.jpg"
    g16 = (np.asarray(Image.fromarray(big).convert("L"), np.uint16) * 257).astype(np.uint16)
    Image.fromarray(g16).save(tmp_path / "g16.png")
    files["16bit"] = tmp_path / "g16.png"
    Image.fromarray(rgb[:10, :10]).save(tmp_path / "tiny.png")  # smaller than the encoder input
    files["tiny"] = tmp_path / "tiny.png"
    rc, out, err = _run(capsys, "query", mem, *files.values(), "--json", "--no-goal")
    assert rc == 0, err
    got = dict(zip(files, (json.loads(x) for x in out.strip().splitlines()), strict=True))
    h, w = big.shape[:2]
    for name in ("plain", "exif", "grey", "16bit"):
        x0, y0, x1, y1 = got[name]["region"]
        assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h, name  # regions of the upright photo
    # the EXIF-rotated JPEG is read upright: it answers like the plain photo
    assert got["exif"]["instance_id"] == got["plain"]["instance_id"]
    assert got["tiny"]["region"] == [0, 0, 10, 10]
    # a box outside the photo is one line
    rc, out, err = _run(capsys, "query", mem, files["plain"], "--box", f"{w + 5},0,{w + 9},9")
    assert rc == 2 and "outside the" in err and len(err.strip().splitlines()) == 1
    rc, out, err = _run(capsys, "query", mem, files["plain"], "--crop", "given")
    assert rc == 2 and "--box" in err
    rc, out, err = _run(
        capsys, "query", mem, files["plain"], "--box", "0,0,40,40", "--json", "--no-goal"
    )
    assert rc == 0 and json.loads(out)["region"] == [0, 0, 40, 40]

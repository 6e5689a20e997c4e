import json

import pytest

from simview.cli.main import main
from simview.observe.table import read_table

hm3d_io = pytest.importorskip("simview.scene.hm3d_io")


@pytest.fixture(scope="module")
def scene_dir(room, tmp_path_factory):
    return hm3d_io.write_scene(room, tmp_path_factory.mktemp("scene"))


COMMON = ["--min-area", "60", "--min-side", "8", "--workers", "1", "--no-progress"]
SMALL = ["--size", "160x120", *COMMON]


def test_explore_then_queries(scene_dir, tmp_path, capsys):
    obs, q = tmp_path / "obs", tmp_path / "q"
    rc = main(
        [
            "explore",
            str(scene_dir),
            "--out",
            str(obs),
            "--spacing",
            "0.6",
            "--headings",
            "4",
            "--pitch",
            "0",
            "-15",
            "--max-points",
            "10",
            *SMALL,
        ]
    )
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(out) == 1 and out[0].startswith("explored")
    s = json.loads((obs / "summary.json").read_text())
    assert s["scene_dir"] == str(scene_dir.resolve()) and s["config"]["pitches"] == [0.0, -15.0]
    assert s["frames"] == s["points"] * 8
    assert read_table(obs, check_crops=True).num_rows == s["crops"]
    rc = main(
        [
            "queries",
            str(scene_dir),
            "--out",
            str(q),
            "--per-instance",
            "2",
            "--obs",
            str(obs),
            "--max-attempts",
            "40",
            "--size",
            "128",
            *COMMON,
        ]
    )
    assert rc == 0 and "queries for 4 instances" in capsys.readouterr().out
    assert read_table(q, check_crops=True).num_rows > 0
    # a second run into the same directory needs --overwrite
    rc = main(
        [
            "explore",
            str(scene_dir),
            "--out",
            str(obs),
            "--spacing",
            "0.6",
            "--headings",
            "4",
            *SMALL,
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not empty" in err[0]


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--spacing", "0"], "spacing"),
        (["--spacing", "-1"], "spacing"),
        (["--out", ""], "empty"),
        (["--out", "/sys/simview-cannot-write"], "cannot write"),
    ],
)
def test_bad_input_is_one_line(scene_dir, tmp_path, capsys, args, msg):
    base = ["explore", str(scene_dir), "--out", str(tmp_path / "o"), *SMALL]
    rc = main(base + args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and msg in err[0], err


def test_missing_scene_is_one_line(tmp_path, capsys):
    rc = main(["explore", str(tmp_path / "nope"), "--out", str(tmp_path / "o"), *SMALL])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "does not exist" in err[0]


def test_queries_with_the_phone_camera(scene_dir, tmp_path, capsys):
    argv = ["queries", str(scene_dir), "--per-instance", "1", "--max-attempts", "40",
            "--size", "96", "--spacing", "0.6", *COMMON]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "r")]) == 0
    assert main([*argv, "--out", str(tmp_path / "p"), "--camera", "phone"]) == 0
    rendered, phone = read_table(tmp_path / "r"), read_table(tmp_path / "p")
    # the same views (seeded), photographed: JPEG images, the boxes and poses kept
    for col in ("instance_id", "x0", "y0", "x1", "y1", "pos_x", "qw"):
        assert rendered.column(col).to_pylist() == phone.column(col).to_pylist()
    assert all(p.endswith(".jpg") for p in phone.column("image").to_pylist())
    s = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert s["camera"]["model"] == "phone" and s["camera"]["jpeg"] is True
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".rendered-")]  # cleaned up
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "x"), "--phone-off", "lens-flare",
                 "--camera", "phone"]) == 2  # fmt: skip
    assert "unknown phone effect" in capsys.readouterr().err


def test_explore_fill_flag_adds_the_fill_points(scene_dir, tmp_path, capsys):
    out = {}
    for name, extra in (("grid", []), ("fill", ["--fill"])):
        obs = tmp_path / name
        rc = main(["explore", str(scene_dir), "--out", str(obs), "--spacing", "1.2",
                   "--headings", "2", *extra, *SMALL])  # fmt: skip
        assert rc == 0, capsys.readouterr().err
        out[name] = json.loads((obs / "summary.json").read_text())
    assert out["fill"]["config"]["fill"] is True and out["grid"]["config"]["fill"] is False
    assert out["fill"]["points"] > out["grid"]["points"]

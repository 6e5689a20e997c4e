import pytest
from eval_helpers import fake_obs_dir

from simview.errors import SimViewError
from simview.eval.homes import check_out_dir, resolve_homes


def test_home_without_queries_is_one_clear_error(tmp_path):
    fake_obs_dir(tmp_path / "w" / "explore")
    with pytest.raises(SimViewError, match="has no queries"):
        resolve_homes([tmp_path / "w"])
    with pytest.raises(SimViewError, match="neither a scene directory"):
        resolve_homes([tmp_path])


def test_scene_dir_work_dir_and_names(tmp_path, tiny_scene_dir):
    w = tmp_path / "a" / "tinyhome"
    fake_obs_dir(w / "explore", scene_dir=str(tiny_scene_dir))
    scene, work, obs = resolve_homes([tiny_scene_dir, w, w / "explore"])
    assert (scene.scene_dir, scene.obs_dir, scene.query_dir) == (tiny_scene_dir, None, None)
    assert work.obs_dir == w / "explore" and work.scene_dir == tiny_scene_dir
    assert work.query_dir is None  # rendered from the scene the observations name
    # names stay unique: the second and third homes are both "tinyhome"
    assert [h.name for h in (scene, work, obs)] == ["tinyhome", "tinyhome-2", "tinyhome-3"]
    with pytest.raises(SimViewError, match="twice"):
        resolve_homes([w, w])
    with pytest.raises(SimViewError, match="no --homes"):
        resolve_homes([])


def test_existing_report_dir_refused_unless_overwrite(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "old.txt").write_text("x")
    with pytest.raises(SimViewError, match="--overwrite"):
        check_out_dir(tmp_path / "r", overwrite=False)
    assert check_out_dir(tmp_path / "r", overwrite=True) == (tmp_path / "r").resolve()
    assert check_out_dir(tmp_path / "new", overwrite=False).is_dir()
    (tmp_path / "f").write_text("")
    with pytest.raises(SimViewError, match="not a directory"):
        check_out_dir(tmp_path / "f", overwrite=True)

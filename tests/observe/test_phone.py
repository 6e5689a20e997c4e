import numpy as np
import pytest

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.observe.phone import (
    EFFECTS,
    PhoneConfig,
    derive_phone_queries,
    phone_jpeg,
    phone_photo,
)
from simview.observe.table import ObservationRecord, ObservationWriter, read_queries


def _image(seed=0, size=96):
    rng = np.random.default_rng(seed)
    base = np.kron(rng.integers(30, 220, (6, 6, 3)), np.ones((size // 6, size // 6, 1)))
    return base.astype(np.uint8)


def test_phone_photo_is_deterministic_by_seed_and_keeps_the_framing():
    img = _image()
    a = phone_photo(img, PhoneConfig(), (0, 5, 1))
    assert a.shape == img.shape and a.dtype == np.uint8
    assert phone_jpeg(img, PhoneConfig(), (0, 5, 1)) == phone_jpeg(img, PhoneConfig(), (0, 5, 1))
    np.testing.assert_array_equal(a, phone_photo(img, PhoneConfig(), (0, 5, 1)))
    assert not np.array_equal(a, phone_photo(img, PhoneConfig(), (0, 5, 2)))
    assert not np.array_equal(a, phone_photo(img, PhoneConfig(seed=1), (1, 5, 1)))


def test_all_effects_off_is_the_rendered_image():
    img = _image()
    out = phone_photo(img, PhoneConfig().without(*EFFECTS), 3)
    np.testing.assert_array_equal(out, img)


@pytest.mark.parametrize("effect", EFFECTS)
def test_each_effect_alone_changes_the_image_and_can_be_switched_off(effect):
    img = _image()
    others = [e for e in EFFECTS if e != effect]
    cfg = PhoneConfig(blur_px=(8.0, 10.0)).without(*others)
    alone = phone_photo(img, cfg, 7)
    assert not np.array_equal(alone, img), effect
    # switching it off leaves every other effect's draw as it was
    full = phone_photo(img, PhoneConfig(blur_px=(8.0, 10.0)), 7)
    off = phone_photo(img, PhoneConfig(blur_px=(8.0, 10.0)).without(effect), 7)
    assert not np.array_equal(full, off), effect


def test_exposure_and_vignette_go_the_right_way():
    img = np.full((64, 64, 3), 128, np.uint8)
    dark = PhoneConfig(exposure_range=(0.5, 0.5)).without(
        "blur", "noise", "white_balance", "jpeg", "vignette"
    )
    assert phone_photo(img, dark, 0).mean() < 100
    vig = PhoneConfig(vignette_strength=(0.3, 0.3)).without(
        "blur", "noise", "white_balance", "jpeg", "exposure"
    )
    v = phone_photo(img, vig, 0).astype(int)
    assert v[32, 32].mean() > v[0, 0].mean() + 10  # corners darker than the centre


def test_bad_settings_and_unknown_effects_are_one_line():
    with pytest.raises(SimViewError, match="jpeg_quality"):
        PhoneConfig(jpeg_quality=(50, 120))
    with pytest.raises(SimViewError, match="unknown phone effect"):
        PhoneConfig().without("lens-flare")


def _pool(src, n):
    """A query pool of ``n`` whole images of instance 3 with their crops (box 20,10-60,50)."""
    w = ObservationWriter(src, queries=True)
    for k in range(n):
        img = _image(k)
        im = w.write_crop(f"3_{k:03d}", img, folder="images")
        c = w.write_crop(f"3_{k:03d}", img[10:50, 20:60])
        w.add(
            ObservationRecord(
                instance_id=3,
                category="chair",
                frame_id=k,
                point_id=-1,
                position=(0.0, 1.0, 0.0),
                rotation=(0.0, 0.0, 0.0, 1.0),
                hfov=90.0,
                width=96,
                height=96,
                bbox=(20, 10, 60, 50),
                mask_area=900,
                truncated=False,
                crop=c,
                visibility=1.0,
                image=im,
            )
        )
    w.finish(instances={"scene": "s", "scene_dir": None, "instances": []}, summary={"queries": n})


def test_derive_phone_queries_writes_jpegs_and_crops_with_the_same_boxes(tmp_path):
    src = tmp_path / "q"
    _pool(src, 2)
    out = tmp_path / "phone"
    s = derive_phone_queries(src, out, PhoneConfig(seed=4))
    assert s["camera"]["model"] == "phone" and s["queries"] == 2
    t = read_queries(out, check_crops=True)
    imgs, crops = t.files("image"), t.files("crop")
    assert all(p.suffix == ".jpg" for p in imgs)
    for im, c in zip(imgs, crops, strict=True):
        photo = open_rgb(im)
        np.testing.assert_array_equal(open_rgb(c), photo[10:50, 20:60])
    # the same again is byte-identical (seeded), and refuses to overwrite without the flag
    first = imgs[0].read_bytes()
    with pytest.raises(SimViewError):
        derive_phone_queries(src, out, PhoneConfig(seed=4))
    derive_phone_queries(src, out, PhoneConfig(seed=4), overwrite=True)
    assert imgs[0].read_bytes() == first


def test_a_subset_of_rows_gets_the_photos_the_whole_pool_would(tmp_path):
    src = tmp_path / "q"
    _pool(src, 3)
    derive_phone_queries(src, tmp_path / "all", PhoneConfig())
    derive_phone_queries(src, tmp_path / "two", PhoneConfig(), rows=[2, 0])
    t = read_queries(tmp_path / "two")
    assert t.values("query_id") == [2, 0]
    for p in t.files("image"):
        assert p.read_bytes() == (tmp_path / "all" / "images" / p.name).read_bytes()
    with pytest.raises(SimViewError, match="rows outside"):
        derive_phone_queries(src, tmp_path / "bad", PhoneConfig(), rows=[5])

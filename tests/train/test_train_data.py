import pytest
import torch

from simview.errors import SimViewError
from simview.train.data import PairSampler, load_crops, read_observations, subsample


def test_read_and_load(obs_dir):
    rows = read_observations(obs_dir)
    assert len(rows) == 24 and {r.instance_id for r in rows} == {3, 7, 11}
    crops = load_crops(rows, 20)
    assert crops.images.shape == (24, 3, 20, 20) and crops.images.dtype == torch.uint8
    assert crops.instance_ids == (3, 7, 11)
    for r, lab in zip(rows, crops.labels.tolist(), strict=True):
        assert crops.instance_ids[lab] == r.instance_id


def test_subsample_is_seeded_and_bounded(make_obs, tmp_path):
    rows = read_observations(make_obs(tmp_path / "o", {1: 9, 2: 2, 5: 6}))
    a = subsample(rows, 3, seed=4)
    assert a == subsample(rows, 3, seed=4)
    counts = {i: sum(r.instance_id == i for r in a) for i in (1, 2, 5)}
    assert counts == {1: 3, 2: 2, 5: 3}
    assert set(a) <= set(rows)
    assert subsample(rows, None, 0) == rows
    with pytest.raises(SimViewError):
        subsample(rows, 0, 0)


def test_cross_view_partners():
    labels = torch.tensor([0, 0, 0, 1, 1, 2, 0])
    s = PairSampler(labels, 3, "cross-view")
    g = torch.Generator().manual_seed(0)
    idx = torch.arange(7).repeat(50)
    part = s.partners(idx, g)
    assert torch.equal(labels[part], labels[idx])
    single = idx == 5  # instance 2 has a single crop: its partner is itself
    assert torch.equal(part[single], idx[single])
    assert (part[~single] != idx[~single]).all()
    # Every other crop of instance 0 is drawn for crop 0.
    assert set(part[idx == 0].tolist()) == {1, 2, 6}
    same = PairSampler(labels, 3, "same-crop")
    assert torch.equal(same.partners(idx, g), idx)
    batches = s.epoch(g)
    assert len(batches) == 2 and all(b[0].shape == (3,) for b in batches)
    with pytest.raises(SimViewError):
        PairSampler(labels, 3, "bogus")


def test_bad_observations(make_obs, tmp_path):
    one = make_obs(tmp_path / "one", {4: 5})
    with pytest.raises(SimViewError, match="at least two instances"):
        load_crops(read_observations(one), 16)
    two = make_obs(tmp_path / "two", {4: 3, 5: 3})
    (two / "crops" / "000002.png").unlink()
    with pytest.raises(SimViewError, match="missing"):
        load_crops(read_observations(two), 16)
    with pytest.raises(SimViewError, match="observations.parquet"):
        read_observations(tmp_path / "nowhere")

"""The FAISS index behind ``retrieve``: exact (flat) equals the scan; IVF finds most top-1s."""

import numpy as np
import pytest
from memory_helpers import make_memory, unit_rows

from simview.errors import SimViewError
from simview.memory.index import IndexConfig, VectorIndex
from simview.memory.retrieve import retrieve

pytest.importorskip("faiss")


def _memory(seed, n=600, n_inst=40, d=24):
    rng = np.random.default_rng(seed)
    vectors = unit_rows(rng, n, d)
    inst = rng.integers(1, n_inst + 1, size=n) * 3
    return make_memory(vectors, inst), rng


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n_instances", [None, 1, 7])
def test_flat_index_equals_the_scan(seed, n_instances):
    mem, rng = _memory(seed)
    q = unit_rows(rng, 9, mem.header.dim)
    ours = retrieve(mem, q, top_k=5, n_instances=n_instances)
    idx = VectorIndex.build(mem, IndexConfig("flat"))
    got = retrieve(mem, q, top_k=5, n_instances=n_instances, index=idx)
    assert len(got) == len(ours)
    for a, b in zip(ours, got, strict=True):
        assert [r.instance_id for r in a.instances] == [r.instance_id for r in b.instances]
        np.testing.assert_allclose(
            [r.score for r in a.instances], [r.score for r in b.instances], atol=1e-5
        )
        assert [r.obs_id for r in a.instances] == [r.obs_id for r in b.instances]
        assert [h.obs_id for h in a.observations] == [h.obs_id for h in b.observations]
        assert [r.category for r in a.instances] == [r.category for r in b.instances]


def test_ivf_recall_is_high_on_near_duplicates():
    # queries that are noisy copies of stored vectors: the setting of a real memory
    mem, rng = _memory(3, n=4000, n_inst=100, d=32)
    rows = rng.choice(len(mem), 50, replace=False)
    q = np.asarray(mem.vectors[rows]) + 0.05 * rng.standard_normal((50, 32)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    exact = [r.best.instance_id for r in retrieve(mem, q, n_instances=1)]
    idx = VectorIndex.build(mem, IndexConfig("ivf", nlist=16, nprobe=4))
    approx = [r.best.instance_id for r in retrieve(mem, q, n_instances=1, index=idx)]
    recall = np.mean(np.equal(exact, approx))
    assert recall >= 0.9, recall
    # all cells probed: IVF is exact
    full = VectorIndex.build(mem, IndexConfig("ivf", nlist=16, nprobe=16))
    assert [r.best.instance_id for r in retrieve(mem, q, n_instances=1, index=full)] == exact


def test_index_refuses_mean_another_memory_and_bad_settings():
    mem, rng = _memory(4)
    other, _ = _memory(5)
    idx = VectorIndex.build(mem)
    q = unit_rows(rng, 2, mem.header.dim)
    with pytest.raises(SimViewError, match="max"):
        retrieve(mem, q, aggregate="mean", index=idx)
    with pytest.raises(SimViewError, match="another memory"):
        retrieve(other, q, index=idx)
    with pytest.raises(SimViewError, match="index must be"):
        IndexConfig("hnsw")
    with pytest.raises(SimViewError, match="nprobe"):
        IndexConfig("ivf", nprobe=0)

import numpy as np
import pytest
from sklearn.cluster import KMeans
from sklearn.metrics import adjusted_rand_score

from simview.eval.ari import kmeans_ari, split_views


def test_split_views_halves_each_instance():
    ids = np.repeat(np.array([3, 5, 8, 9]), [10, 7, 2, 1])
    s = split_views(ids, seed=0)
    assert len(np.intersect1d(s.train, s.test)) == 0
    np.testing.assert_array_equal(np.sort(np.concatenate([s.train, s.test])), np.arange(len(ids)))
    tr = dict(zip(*np.unique(ids[s.train], return_counts=True), strict=True))
    te = dict(zip(*np.unique(ids[s.test], return_counts=True), strict=True))
    assert tr == {3: 5, 5: 4, 8: 1, 9: 1}  # round(3.5) = 4 (banker's), one view → train
    assert te == {3: 5, 5: 3, 8: 1}
    s2 = split_views(ids, seed=0)
    np.testing.assert_array_equal(s.train, s2.train)
    assert not np.array_equal(s.train, split_views(ids, seed=1).train)


def test_kmeans_ari_separated_clusters_is_one_and_noise_is_near_zero():
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(4, 16)) * 10
    ids = np.repeat(np.arange(1, 5), 20)
    x = centres[ids - 1] + rng.normal(scale=0.1, size=(len(ids), 16))
    assert kmeans_ari(x, ids, seed=0) == pytest.approx(1.0)
    noise = rng.normal(size=(len(ids), 16))
    assert abs(kmeans_ari(noise, ids, seed=0)) < 0.1


def test_kmeans_ari_matches_sklearn_on_the_same_clusters():
    rng = np.random.default_rng(1)
    ids = np.repeat(np.arange(6), 9)
    x = rng.normal(size=(len(ids), 5)) + ids[:, None] * 0.4
    pred = KMeans(n_clusters=6, n_init=4, random_state=7).fit_predict(x)
    assert kmeans_ari(x, ids, seed=7, n_init=4) == pytest.approx(adjusted_rand_score(ids, pred))


def test_kmeans_ari_bad_input():
    with pytest.raises(ValueError):
        kmeans_ari(np.zeros((4, 2)), np.ones(4))
    with pytest.raises(ValueError):
        kmeans_ari(np.zeros((2, 2)), np.array([1, 2]))

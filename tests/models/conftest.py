from __future__ import annotations

import pytest


@pytest.fixture
def no_weights_dirs(tmp_path, monkeypatch):
    """Point $SIMVIEW_WEIGHTS and ~ at empty temp dirs (the real cache is never consulted)."""
    wdir = tmp_path / "weights"
    wdir.mkdir()
    monkeypatch.setenv("SIMVIEW_WEIGHTS", str(wdir))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    return wdir


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """One intra-op thread: the 2 cores are shared, and OpenMP spin-waiting under
    oversubscription makes multi-threaded forwards several times slower."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

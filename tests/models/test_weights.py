"""Weight files: the sha256 cache and the key/shape check of every loader."""

from __future__ import annotations

import hashlib

import pytest
import torch

from simview.errors import SimViewError
from simview.models import sha256_file
from simview.models.weights import check_layout, load_exact


def test_sha256_cache_follows_the_file(tmp_path):
    p = tmp_path / "w.bin"
    p.write_bytes(b"abc")
    assert sha256_file(p) == hashlib.sha256(b"abc").hexdigest()
    p.write_bytes(b"abcd")  # new size (and mtime) → recomputed
    assert sha256_file(p) == hashlib.sha256(b"abcd").hexdigest()


def test_check_layout_names_missing_unexpected_and_mismatched_keys():
    layout = {"a": (2, 3), "b": (4,), "n": ()}
    check_layout(layout, {"a": torch.zeros(2, 3), "b": torch.zeros(4), "n": torch.tensor(0)},
                 what="x", path="f")  # fmt: skip
    with pytest.raises(SimViewError) as e:
        check_layout(
            layout, {"a": torch.zeros(3, 2), "c": torch.zeros(1)}, what="a thing", path="f"
        )
    msg = str(e.value)
    assert msg.startswith(
        "f is not a thing: 2 missing keys (e.g. b, n); 1 unexpected keys (e.g. c)"
    )
    assert msg.endswith("1 shape mismatches (e.g. a: file (3, 2) vs model (2, 3))")


def test_load_exact_loads_or_names_the_difference():
    src, dst = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    load_exact(dst, src.state_dict(), what="a linear layer", path="f")
    torch.testing.assert_close(dst.weight, src.weight, rtol=0, atol=0)
    with pytest.raises(SimViewError, match="f is not a linear layer: 1 missing keys"):
        load_exact(dst, {"weight": src.weight}, what="a linear layer", path="f")

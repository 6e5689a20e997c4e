"""Golden files of the home generator: written homes must stay byte-identical.

The hashes were taken from the generator before it was split into layout, structure,
programmes, pieces and placement; any change to the random draws, their order, the geometry
or the writer changes them. A deliberate change to the generator updates these hashes (and
invalidates cached homes), so say so in the change. The ``.glb`` files embed PNG textures, so a
different zlib could also change their bytes; the ``.semantic.txt`` hashes do not depend on it.
"""

from __future__ import annotations

import hashlib

import pytest

from simview.scene.generate import HomeConfig, generate_home
from simview.scene.hm3d_io import write_scene

GOLDEN = {
    ("default", 0): {
        ".glb": "1dbfe37282b74a621fd7bd4df2f93f1d70dce21cea4415c8251af833eed252ed",
        ".semantic.glb": "313c68c6acee8b3c92a61bb3d3c50246aa9f051edde11d7b108e62aea3015ea0",
        ".semantic.txt": "423653a5ad7833a99aac9544b71e7439b6e158885df8c17f050dae1807599704",
    },
    ("small", 0): {
        ".glb": "a2ee3d42534ab5457c1283d6b9497cdf3945f5861d6f4c158d02944e3f771daa",
        ".semantic.glb": "bf7bee4d833a024a29f798deed78657ca1a6d141aa8c122da08274bd3e819ba4",
        ".semantic.txt": "fa31158964d613e380744e15f49bb2c68626e898fba09ecffb4d2831f8a446ca",
    },
    ("small", 7): {
        ".glb": "a06c3b87f6809ddfde8249fe8a9996cc8d2de5fd30cc428f75c9f32699b41f3b",
        ".semantic.glb": "beaf3c3aa0b5ef62b9e77227ca4d2f379e0823e5c28ff08ce65350163b180cd2",
        ".semantic.txt": "c375d927f1be6ac47ea684edbd828dfb30e535f41e81a2dd467e4393e531ec62",
    },
}

CONFIGS = {
    "default": HomeConfig(),
    "small": HomeConfig(min_rooms=3, max_rooms=3, min_area=40.0, max_area=60.0, texture_size=64),
}


@pytest.mark.parametrize(("config", "seed"), sorted(GOLDEN))
def test_written_home_matches_its_golden_hashes(config: str, seed: int, tmp_path) -> None:
    out = write_scene(generate_home(seed, CONFIGS[config]), tmp_path)
    name = f"home-{seed:04d}"
    got = {
        p.name.removeprefix(name): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.iterdir())
    }
    assert got == GOLDEN[(config, seed)]

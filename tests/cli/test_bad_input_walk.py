"""Every subcommand, given a bad input, exits 2 with one stderr line and no traceback.

The walk is over the parser itself: a subcommand added without a case here fails
``test_every_subcommand_has_a_case``. Two bad inputs per command: a path that does not exist, and
a file of garbage where the command expects its input (a directory, a scene, a table, an image).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from simview.cli.main import build_parser

#: command -> argv with {bad} for the bad input, {file} for a garbage file (for commands whose
#: only input is where they write) and {out} for a fresh output path.
CASES: dict[str, list[str]] = {
    "scene generate": ["scene", "generate", "--seed", "0", "--out", "{file}/home"],
    "scene info": ["scene", "info", "{bad}"],
    "scene render": [
        "scene",
        "render",
        "{bad}",
        "--position",
        "0,1,0",
        "--yaw",
        "0",
        "--out",
        "{out}.png",
    ],
    "scene import scannet": ["scene", "import", "scannet", "{bad}", "--out", "{out}"],
    "assets fetch": ["assets", "fetch", "--from", "{bad}", "--root", "{out}"],
    "assets list": ["assets", "list", "--root", "{bad}"],
    "explore": ["explore", "{bad}", "--out", "{out}"],
    "queries": ["queries", "{bad}", "--out", "{out}"],
    "weights list": ["weights", "list"],  # bad input: $SIMVIEW_WEIGHTS
    "register": ["register", "{bad}", "--out", "{out}"],
    "query": ["query", "{bad}", "{bad}"],
    "calibrate": ["calibrate", "{bad}"],
    "finetune": ["finetune", "{bad}", "--out", "{out}"],
    "pipeline": ["pipeline", "{bad}", "--out", "{out}"],
    "evaluate": ["evaluate", "--homes", "{bad}", "--out", "{out}"],
    "demo": ["demo", "--out", "{file}"],
    "import miro": ["import", "miro", "{bad}", "--out", "{out}"],
    "import objectpi": ["import", "objectpi", "{bad}", "--out", "{out}"],
    "observe-frames": ["observe-frames", "{bad}", "--scene", "{bad}", "--out", "{out}"],
    "map": ["map", "{bad}", "--out", "{out}"],
    "episodes": ["episodes", "{bad}", "--out", "{out}"],
    "navigate": ["navigate", "{bad}", "--episodes", "{bad}", "--out", "{out}"],
    "serve": ["serve", "{bad}", "--port", "0", "--token-file", "{out}"],
}


def _leaf_commands(p: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[str]:
    subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [" ".join(prefix)]
    return [c for name, sp in subs[0].choices.items() for c in _leaf_commands(sp, (*prefix, name))]


def test_every_subcommand_has_a_case() -> None:
    assert sorted(_leaf_commands(build_parser())) == sorted(CASES)


def _garbage(path: Path) -> Path:
    path.write_bytes(b"\x89PNG\r\n\x1a\n not really\x00\xff" * 7)
    return path


def _refused(tmp_path: Path, argv: list[str], env: dict[str, str] | None = None) -> str:
    """Run ``simview ARGV``; assert exit 2, one stderr line, nothing new under tmp_path."""
    before = set(tmp_path.rglob("*"))
    out = subprocess.run(
        [sys.executable, "-m", "simview", *argv],
        capture_output=True,
        text=True,
        env=env or {**os.environ, "SIMVIEW_MALLOC_TUNING": "0"},
        timeout=120,
        stdin=subprocess.DEVNULL,
    )
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr[-2000:]
    # nothing half-written: a failed command leaves no new files behind (hidden temps included)
    assert set(tmp_path.rglob("*")) == before
    return lines[0]


@pytest.mark.parametrize("kind", ["missing", "garbage"])
@pytest.mark.parametrize("command", sorted(CASES))
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, command: str, kind: str) -> None:
    bad = tmp_path / "nothing-here" if kind == "missing" else _garbage(tmp_path / "garbage.bin")
    file = _garbage(tmp_path / "not-a-directory")
    argv = [a.format(bad=bad, file=file, out=tmp_path / "out") for a in CASES[command]]
    env = {**os.environ, "SIMVIEW_MALLOC_TUNING": "0"}
    if command == "weights list":
        env["SIMVIEW_WEIGHTS"] = str(_garbage(tmp_path / "weights-file"))
    assert "error" in _refused(tmp_path, argv, env)


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: The flags that take a command past one machine (docs/scale.md): a bad value is one line, and
#: nothing is started or written (no Ray, no process, no report directory).
SCALE_CASES: dict[str, list[str]] = {
    "demo --ray unreachable": ["demo", "--out", "{out}", "--ray", "127.0.0.1:{port}"],
    "evaluate --ray unreachable": [
        "evaluate", "--homes", "{bad}", "--out", "{out}", "--ray", "127.0.0.1:{port}",
    ],
    "demo --ray malformed": ["demo", "--out", "{out}", "--ray", "no-port-here"],
    "demo --ray-cpus without --ray": ["demo", "--out", "{out}", "--ray-cpus", "2"],
    "finetune --nproc over the cores": ["finetune", "{bad}", "--out", "{out}", "--nproc", "999"],
    "finetune --nproc 0": ["finetune", "{bad}", "--out", "{out}", "--nproc", "0"],
}  # fmt: skip
#: Asking for CUDA where there is none (skipped on a machine with a CUDA GPU).
CUDA_CASES: dict[str, list[str]] = {
    "demo --device cuda": ["demo", "--out", "{out}", "--device", "cuda"],
    "evaluate --device cuda": [
        "evaluate", "--homes", "{bad}", "--out", "{out}", "--device", "cuda",
    ],
    "finetune --device cuda": ["finetune", "{bad}", "--out", "{out}", "--device", "cuda"],
    "finetune --nproc 2 --device cuda": [
        "finetune", "{bad}", "--out", "{out}", "--nproc", "2", "--device", "cuda",
    ],
}  # fmt: skip


def _has_cuda() -> bool:
    import torch

    return bool(torch.cuda.is_available())


@pytest.mark.parametrize("case", sorted(SCALE_CASES) + sorted(CUDA_CASES))
def test_scale_flags_bad_value_is_one_line_and_nothing_started(tmp_path: Path, case: str) -> None:
    if case in CUDA_CASES and _has_cuda():
        pytest.skip("this machine has CUDA")
    tmpl = SCALE_CASES.get(case) or CUDA_CASES[case]
    bad = _garbage(tmp_path / "garbage.bin")
    argv = [a.format(bad=bad, out=tmp_path / "out", port=_closed_port()) for a in tmpl]
    line = _refused(tmp_path, argv)
    word = {"ray": "--ray", "nproc": "--nproc", "cuda": "cuda"}
    assert any(w in line for k, w in word.items() if k in case), line


#: ``--map built`` settings out of range, for evaluate and the demo: refused before anything runs.
MAP_CASES: dict[str, list[str]] = {
    "demo --voxel 0": ["demo", "--out", "{out}", "--map", "built", "--voxel", "0"],
    "demo --depth-noise -1": ["demo", "--out", "{out}", "--map", "built", "--depth-noise", "-1"],
    "evaluate --voxel 2": [
        "evaluate", "--homes", "{bad}", "--out", "{out}", "--map", "built", "--voxel", "2",
    ],
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(MAP_CASES))
def test_built_map_bad_setting_is_one_line_and_nothing_written(tmp_path: Path, case: str) -> None:
    bad = _garbage(tmp_path / "garbage.bin")
    argv = [a.format(bad=bad, out=tmp_path / "out") for a in MAP_CASES[case]]
    line = _refused(tmp_path, argv)
    assert ("--voxel" in line) or ("--depth-noise" in line), line

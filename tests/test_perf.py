"""simview.perf.tune_malloc: raises glibc's thresholds once; opt-out by environment."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from simview.perf import tune_malloc

CODE = "from simview.perf import tune_malloc; print(tune_malloc(), tune_malloc())"


def _run(env_value: str | None) -> str:
    env = dict(os.environ)
    env.pop("SIMVIEW_MALLOC_TUNING", None)
    if env_value is not None:
        env["SIMVIEW_MALLOC_TUNING"] = env_value
    out = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")
def test_tune_malloc_on_glibc_and_idempotent():
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")
    assert _run(None) == "True True"


def test_tune_malloc_opt_out():
    assert _run("0") == "False False"


def test_tune_malloc_returns_a_bool_in_process():
    assert isinstance(tune_malloc(), bool)

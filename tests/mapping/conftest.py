from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

pytest.importorskip("open3d", reason="the mapping extra (open3d-cpu) is not installed")

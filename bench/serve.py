"""Benchmark the HTTP service: N concurrent clients on loopback against one home's memory.

Starts ``simview serve MEM_DIR`` in a subprocess on a free loopback port, lets ``--clients``
threads each post query images (crops of the memory itself, round robin) for ``--seconds``,
and reports throughput, p50 / p95 / p99 latency and errors, beside the in-process latency of
:func:`simview.nav.locate.locate` (the same query, no HTTP) measured in the same run::

    python bench/serve.py [MEM_DIR] [--clients 8] [--seconds 20] [--workers 4]

MEM_DIR: a memory, e.g. the one ``make demo`` registers for a home (look for a directory
holding ``header.json`` under ``demo_out/``). Without it, a small memory of the generated home
of seed 0 is built first under ``--work`` (explore at 2 m spacing + register with effnet-lite0;
a few minutes on a laptop CPU).
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build_memory(work: Path) -> Path:
    """A memory of the generated home of seed 0 (explored coarsely) under ``work``."""
    from simview.memory.store import Memory
    from simview.models import build_encoder
    from simview.observe.explore import ExploreConfig, explore
    from simview.scene.generate import generate_home
    from simview.scene.hm3d_io import load_scene, write_scene

    mem = work / "home-0-memory"
    if (mem / "header.json").is_file():
        return mem
    scene_dir = work / "home-0-scene"
    if not scene_dir.exists():
        write_scene(generate_home(0), scene_dir)
    obs = work / "home-0-obs"
    if not (obs / "observations.parquet").is_file():
        cfg = ExploreConfig(spacing=2.0, headings=4, width=320, height=240, workers=2)
        explore(load_scene(scene_dir), obs, cfg, scene_dir=scene_dir)
    Memory.build([obs], build_encoder("effnet-lite0"), encoder_spec="effnet-lite0").save(mem)
    return mem


def percentiles(xs: list[float]) -> tuple[float, float, float]:
    if not xs:
        return (float("nan"),) * 3
    q = statistics.quantiles(xs, n=100, method="inclusive") if len(xs) > 1 else xs * 99
    return q[49], q[94], q[98]


def in_process(mem_dir: Path, images: list[Path], seconds: float) -> list[float]:
    """Latencies of locate() on the images (goals cached as the service does)."""
    from simview.memory.query import memory_encoder
    from simview.memory.store import Memory
    from simview.nav.locate import GoalCache, load_goal_context, locate

    memory = Memory.load(mem_dir)
    encoder = memory_encoder(memory)
    goals = GoalCache(load_goal_context(memory)[0])
    for img in images:  # warm-up: each instance's goal is computed once, then cached
        locate(memory, [img], goals=goals, top_k=5, encoder=encoder)
    out: list[float] = []
    end = time.perf_counter() + seconds
    k = 0
    while time.perf_counter() < end or k < len(images):
        t0 = time.perf_counter()
        locate(memory, [images[k % len(images)]], goals=goals, top_k=5, encoder=encoder)
        out.append(time.perf_counter() - t0)
        k += 1
    return out


def over_http(url: str, images: list[Path], clients: int, seconds: float, home: str):
    import httpx

    lat: list[float] = []
    errors: list[str] = []
    lock = threading.Lock()
    data = [p.read_bytes() for p in images]
    start = threading.Barrier(clients + 1)

    def client(k: int) -> None:
        with httpx.Client(base_url=url, timeout=120) as c:
            start.wait()
            end = time.perf_counter() + seconds
            i = k
            while time.perf_counter() < end:
                t0 = time.perf_counter()
                try:
                    r = c.post(f"/v1/homes/{home}/query", files={"image": data[i % len(data)]})
                    ok = r.status_code == 200
                    why = "" if ok else f"HTTP {r.status_code}: {r.text[:100]}"
                except httpx.HTTPError as e:
                    ok, why = False, repr(e)
                dt = time.perf_counter() - t0
                with lock:
                    (lat.append(dt) if ok else errors.append(why))
                i += clients

    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    for t in threads:
        t.start()
    start.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    return lat, errors, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mem_dir", nargs="?", type=Path, default=None, help="memory directory")
    ap.add_argument("--clients", type=int, default=8, help="concurrent clients (8)")
    ap.add_argument("--seconds", type=float, default=20.0, help="load duration (20)")
    ap.add_argument("--workers", type=int, default=4, help="simview serve --workers (4)")
    ap.add_argument("--images", type=int, default=16, help="distinct query images (16)")
    ap.add_argument(
        "--work", type=Path, default=Path(tempfile.gettempdir()) / "simview-bench-serve"
    )
    args = ap.parse_args(argv)
    if args.clients < 1 or args.seconds <= 0:
        ap.error("--clients must be >= 1 and --seconds > 0")

    from simview.memory.store import Memory

    mem_dir = args.mem_dir or build_memory(args.work)
    memory = Memory.load(mem_dir)
    step = max(1, len(memory) // args.images)
    images = [Path(str(c)) for c in memory.crop[::step][: args.images]]
    local = in_process(mem_dir, images, min(5.0, args.seconds / 4))

    args.work.mkdir(parents=True, exist_ok=True)
    log = args.work / "serve.log"
    cmd = [sys.executable, "-m", "simview", "serve", f"bench={mem_dir}", "--port", "0",
           "--workers", str(args.workers), "--token-file", str(args.work / "token")]  # fmt: skip
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
    try:
        url = ""
        deadline = time.monotonic() + 300
        while not url and time.monotonic() < deadline:
            m = re.search(r"(http://127\.0\.0\.1:\d+)/", log.read_text())
            if m:
                url = m.group(1)
            elif proc.poll() is not None:
                print(log.read_text(), file=sys.stderr)
                return 1
            time.sleep(0.2)
        for img in images:  # warm-up: as in-process, each goal once
            over_http(url, [img], 1, 0.01, "bench")
        lat, errors, wall = over_http(url, images, args.clients, args.seconds, "bench")
    finally:
        proc.terminate()
        proc.wait(30)

    h = memory.header
    print(f"memory {mem_dir}: {len(memory)} vectors, {h.n_instances} instances, {h.encoder}")
    print(f"{args.clients} clients, {args.seconds:g} s, serve --workers {args.workers}\n")
    print("| path | requests | throughput (req/s) | p50 (ms) | p95 (ms) | p99 (ms) | errors |")
    print("|---|---|---|---|---|---|---|")
    p = percentiles(local)
    rate = len(local) / sum(local)
    print(f"| in-process locate() | {len(local)} | {rate:.1f} | "
          f"{p[0] * 1e3:.1f} | {p[1] * 1e3:.1f} | {p[2] * 1e3:.1f} | 0 |")  # fmt: skip
    p = percentiles(lat)
    print(f"| HTTP POST /query | {len(lat)} | {len(lat) / wall:.1f} | "
          f"{p[0] * 1e3:.1f} | {p[1] * 1e3:.1f} | {p[2] * 1e3:.1f} | {len(errors)} |")  # fmt: skip
    for e in sorted(set(errors))[:5]:
        print(f"error: {e}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Retrieval latency: simview.memory.retrieve against a plain NumPy baseline, same run.

Memory: N random unit vectors of d = 1280 (float32; generated in chunks), one instance per
``--per-instance`` vectors (ids drawn at random, so instances have varying sizes). Each method
answers with the top-5 instances (per-instance max cosine, eq. 2–3) and the top-5 nearest
observations, for one query and for a batch of 100 queries.

Baseline (the obvious code): ``sims = V @ q`` (one matrix product for the whole batch), then per
query ``np.maximum.at(m, instance_index, sims)`` for the per-instance max, ``argpartition`` for
the top instances and observations. At the smallest size a Python-dict loop baseline is timed too.
Ours: :func:`simview.memory.retrieve.retrieve` (blocked product, segment max with
``np.maximum.reduceat`` over rows sorted by instance). Results are checked to agree.

With ``--faiss`` the optional FAISS index (:mod:`simview.memory.index`) gets its own table:
exact ``IndexFlatIP`` (its top-5 instances checked equal to ours) and ``IndexIVFFlat`` (recall@1
of the top-1 instance against the exact answer, on queries that are noisy copies of stored
vectors, as real queries are near their instance's crops), build and search times, speed-up.

Usage: ``python bench/retrieve.py [--sizes 10000 100000 1000000] [--no-fp16] [--faiss]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from functools import partial

import numpy as np

from simview.memory.encoding import EncoderSignature
from simview.memory.retrieve import retrieve
from simview.memory.store import InstanceRecord, Memory, MemoryHeader, Source

TOP = 5


def make_vectors(n: int, d: int, seed: int, chunk: int = 65536) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = np.empty((n, d), np.float32)
    for a in range(0, n, chunk):
        blk = v[a : a + chunk]
        blk[:] = rng.standard_normal(blk.shape, dtype=np.float32)
        blk /= np.linalg.norm(blk, axis=1, keepdims=True)
    return v


def make_memory(v: np.ndarray, inst: np.ndarray) -> Memory:
    n, d = v.shape
    sig = EncoderSignature("bench", "0" * 64, {}, d)
    ids = np.unique(inst)
    recs = {int(i): InstanceRecord(int(i), "x", -1, (0.0, 0.0, 0.0), None, None, 0) for i in ids}
    header = MemoryHeader(
        sig.name, sig.name, None, sig.weights_sha256, sig.preprocess, d, str(v.dtype), n,
        len(ids), (Source("bench", None, None, None, n, 0),),
    )  # fmt: skip
    crops = np.full(n, "", dtype=object)
    z32 = np.zeros(n, np.int32)
    return Memory(
        header, v, np.arange(n, dtype=np.int64), inst, crops, z32, z32.astype(np.int64), recs
    )


def baseline(v: np.ndarray, inst_index: np.ndarray, n_inst: int, q: np.ndarray):
    """Plain NumPy: one product, then np.maximum.at per query."""
    sims = q @ v.T  # (B, N)
    out = []
    for s in sims:
        m = np.full(n_inst, -np.inf, np.float32)
        np.maximum.at(m, inst_index, s)
        top_i = np.argpartition(-m, TOP - 1)[:TOP]
        top_i = top_i[np.argsort(-m[top_i])]
        top_o = np.argpartition(-s, TOP - 1)[:TOP]
        top_o = top_o[np.argsort(-s[top_o])]
        out.append((top_i, m[top_i], top_o))
    return out


def dict_loop(v: np.ndarray, inst: np.ndarray, q: np.ndarray):
    """The most naive code: a Python loop over vectors into a dict."""
    sims = q @ v.T
    out = []
    for s in sims:
        best: dict[int, float] = {}
        for i, c in zip(inst.tolist(), s.tolist(), strict=True):
            if c > best.get(i, -2.0):
                best[i] = c
        out.append(sorted(best.items(), key=lambda t: -t[1])[:TOP])
    return out


def timeit(fn, repeats: int) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--dim", type=int, default=1280)
    ap.add_argument("--per-instance", type=int, default=50)
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--no-fp16", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--faiss", action="store_true", help="only the FAISS table (flat, IVF)")
    ap.add_argument("--nprobe", type=int, default=16)
    args = ap.parse_args()
    if args.faiss:
        faiss_rows(args)
        return
    print(
        f"# bench/retrieve.py  d={args.dim}  1 instance / {args.per_instance} vectors  "
        f"batch={args.batch}  numpy {np.__version__}  {platform.processor() or platform.machine()}"
        f"  cpus={os.cpu_count()}  OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    )
    rows = []
    for n in args.sizes:
        v = make_vectors(n, args.dim, args.seed)
        n_inst = max(1, n // args.per_instance)
        rng = np.random.default_rng(args.seed + 1)
        inst = np.sort(rng.integers(1, n_inst + 1, n)).astype(np.int32)
        mem = make_memory(v, inst)
        _, inst_index = np.unique(inst, return_inverse=True)
        k_inst = int(inst_index.max()) + 1
        q = make_vectors(args.batch, args.dim, args.seed + 2)
        q1 = q[:1]
        # agreement check
        ours = retrieve(mem, q[:3], top_k=TOP, n_instances=TOP)
        ref = baseline(v, inst_index, k_inst, q[:3])
        for r, (_ti, ts, to) in zip(ours, ref, strict=True):
            np.testing.assert_allclose([x.score for x in r.instances], ts, atol=1e-5)
            assert [x.obs_id for x in r.observations] == to.tolist()
        reps1 = 20 if n <= 100_000 else 3
        repsb = 5 if n <= 100_000 else 1
        ours_fn = partial(retrieve, top_k=TOP, n_instances=TOP)
        base_fn = partial(baseline, v, inst_index, k_inst)
        t = {
            "ours_1": timeit(partial(ours_fn, mem, q1), reps1),
            "base_1": timeit(partial(base_fn, q1), reps1),
            "ours_b": timeit(partial(ours_fn, mem, q), repsb),
            "base_b": timeit(partial(base_fn, q), repsb),
        }
        if n <= 10_000:
            t["dict_1"] = timeit(partial(dict_loop, v, inst, q1), 5)
        del base_fn
        if not args.no_fp16:
            v16 = np.empty(v.shape, np.float16)
            for a in range(0, n, 65536):
                v16[a : a + 65536] = v[a : a + 65536]
            del mem, v
            mem16 = make_memory(v16, inst)
            t["f16_1"] = timeit(partial(ours_fn, mem16, q1), max(1, reps1 // 3))
            t["f16_b"] = timeit(partial(ours_fn, mem16, q), repsb)
            del mem16, v16
        else:
            del mem, v
        rows.append((n, n_inst, t))

    def ms(x: float | None) -> str:
        return "-" if x is None else f"{1e3 * x:.2f}"

    b = args.batch
    print()
    print(
        f"| vectors | instances | ours 1 q (ms) | baseline 1 q (ms) | speed-up | ours {b} q (ms) "
        f"| baseline {b} q (ms) | speed-up | ours fp16 1 q (ms) | ours fp16 {b} q (ms) |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n, k, t in rows:
        print(
            f"| {n:,} | {k:,} | {ms(t['ours_1'])} | {ms(t['base_1'])} | "
            f"{t['base_1'] / t['ours_1']:.2f}× | {ms(t['ours_b'])} | {ms(t['base_b'])} | "
            f"{t['base_b'] / t['ours_b']:.2f}× | {ms(t.get('f16_1'))} | {ms(t.get('f16_b'))} |"
        )
    for n, _, t in rows:
        if "dict_1" in t:
            print(
                f"\nPython-dict loop baseline at {n:,} vectors, 1 query: {ms(t['dict_1'])} ms "
                f"({t['dict_1'] / t['ours_1']:.1f}× ours)"
            )


def faiss_rows(args: argparse.Namespace) -> None:
    """The FAISS table: flat (exact, equal to ours) and IVF (recall@1, speed-up)."""
    import faiss

    from simview.memory.index import IndexConfig, VectorIndex

    print(
        f"# bench/retrieve.py --faiss  d={args.dim}  1 instance / {args.per_instance} vectors  "
        f"batch={args.batch}  faiss {faiss.__version__}  threads={faiss.omp_get_max_threads()}"
    )
    rows = []
    for n in args.sizes:
        v = make_vectors(n, args.dim, args.seed)
        n_inst = max(1, n // args.per_instance)
        rng = np.random.default_rng(args.seed + 1)
        inst = np.sort(rng.integers(1, n_inst + 1, n)).astype(np.int32)
        mem = make_memory(v, inst)
        pick = rng.choice(n, args.batch, replace=False)
        noise = rng.standard_normal((args.batch, args.dim)).astype(np.float32)
        q = v[pick] + 0.5 * noise / np.sqrt(args.dim)  # noise of norm ~0.5: cosine ~0.9
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        ours_fn = partial(retrieve, mem, q, top_k=TOP, n_instances=TOP)
        exact = ours_fn()
        t = {"ours_b": timeit(ours_fn, 1 if n > 100_000 else 3)}
        for kind in ("flat", "ivf"):
            t0 = time.perf_counter()
            idx = VectorIndex.build(mem, IndexConfig(kind, nprobe=args.nprobe))
            t[f"{kind}_build"] = time.perf_counter() - t0
            fn = partial(retrieve, mem, q, top_k=TOP, n_instances=TOP, index=idx)
            got = fn()
            t[f"{kind}_b"] = timeit(fn, 1 if n > 100_000 else 3)
            t[f"{kind}_1"] = timeit(partial(retrieve, mem, q[:1], top_k=TOP, index=idx,
                                            n_instances=TOP), 5)  # fmt: skip
            same = [
                [r.instance_id for r in a.instances] == [r.instance_id for r in b.instances]
                for a, b in zip(exact, got, strict=True)
            ]
            t[f"{kind}_same5"] = float(np.mean(same))
            t[f"{kind}_r1"] = float(
                np.mean(
                    [
                        a.best.instance_id == b.best.instance_id
                        for a, b in zip(exact, got, strict=True)
                    ]
                )
            )
            t[f"{kind}_nlist"] = getattr(idx.index, "nlist", 0)
            del idx, fn
        t["ours_1"] = timeit(partial(retrieve, mem, q[:1], top_k=TOP, n_instances=TOP), 5)
        rows.append((n, n_inst, t))
        del mem, v

    def ms(x: float) -> str:
        return f"{1e3 * x:.2f}"

    b = args.batch
    print()
    print(
        f"| vectors | ours {b} q (ms) | flat {b} q (ms) | flat = ours (top-5 ids) | "
        f"IVF nlist / nprobe | IVF build (s) | IVF {b} q (ms) | IVF recall@1 | "
        f"IVF speed-up vs ours | ours 1 q (ms) | IVF 1 q (ms) |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n, _k, t in rows:
        print(
            f"| {n:,} | {ms(t['ours_b'])} | {ms(t['flat_b'])} | {t['flat_same5']:.2f} | "
            f"{t['ivf_nlist']} / {args.nprobe} | {t['ivf_build']:.1f} | {ms(t['ivf_b'])} | "
            f"{t['ivf_r1']:.2f} | {t['ours_b'] / t['ivf_b']:.1f}× | {ms(t['ours_1'])} | "
            f"{ms(t['ivf_1'])} |"
        )


if __name__ == "__main__":
    main()

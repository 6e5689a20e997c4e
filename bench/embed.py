"""Embedding throughput: the whole pipeline from PNG files vs the bare model on ready tensors.

Writes N crops of real photos (skimage, random positions/sizes/aspect ratios, some black-padded
like observation crops) to a temp dir, then, in the same run and interleaved:

* bare:     ``encoder(x)`` (PyTorch) on pre-decoded, pre-normalised channels_last batches,
* pipeline: ``embed_images(encoder, paths)`` (decode + resize/crop in threads, normalise,
            forward, L2-normalise) with PyTorch (``SIMVIEW_ONNXRUNTIME=0``),
* onnx:     the same ``embed_images`` with ONNX Runtime (:mod:`simview.models.ort`; fp32 only,
            when installed).

Reports the best images/s of each over ``--repeats`` rounds, pipeline / bare (floor 0.85) and
onnx / pipeline (the speed-up of ONNX Runtime, same process, interleaved rounds).

With ONNX Runtime it also times the bare ONNX model on the ready batches twice, interleaved:
one session with the batch axis left free (as exported) against one with it fixed to the batch
size (what :mod:`simview.models.ort` makes), and checks the outputs are the same.

    python bench/embed.py [--encoder effnet-lite0] [--n 256] [--precision fp32|bf16|auto|all]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from simview.models import build_encoder, embed_images, ort, preprocess_image
from simview.models.embed import cpu_has_fast_bf16, resolve_precision


def photos() -> list[np.ndarray]:
    import skimage.data as d

    out = [d.chelsea(), d.coffee(), d.astronaut(), d.rocket(), d.stereo_motorcycle()[0]]
    out += [d.hubble_deep_field(), d.immunohistochemistry(), d.retina()]
    return out


def write_crops(out: Path, n: int, seed: int = 0) -> list[Path]:
    rng = np.random.default_rng(seed)
    src = photos()
    paths = []
    for i in range(n):
        p = src[i % len(src)]
        h, w = p.shape[:2]
        s = int(rng.integers(48, min(h, w) // 2 + 48))
        ch, cw = s, int(s * rng.uniform(0.5, 1.0))
        if rng.random() < 0.5:
            ch, cw = cw, ch
        y, x = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
        crop = p[y : y + ch, x : x + cw]
        side = max(ch, cw)  # square, black-padded like an observation crop
        sq = np.zeros((side, side, 3), np.uint8)
        oy, ox = (side - ch) // 2, (side - cw) // 2
        sq[oy : oy + ch, ox : ox + cw] = crop
        size = int(rng.integers(64, 400))
        img = Image.fromarray(sq).resize((size, size), Image.Resampling.BILINEAR)
        paths.append(out / f"{i:05d}.png")
        img.save(paths[-1])
    return paths


def bare_rate(enc, batches: list[torch.Tensor], precision: str) -> float:
    ac = torch.autocast("cpu", dtype=torch.bfloat16) if precision == "bf16" else nullcontext()
    n = sum(len(b) for b in batches)
    t = time.perf_counter()
    with torch.inference_mode(), ac:
        for x in batches:
            f = enc(x).float()
            f = f / f.norm(dim=1, keepdim=True)
    return n / (time.perf_counter() - t)


def pipe_rate(enc, paths, precision, batch_size, workers, onnx: bool = False) -> float:
    old = os.environ.get(ort.ENV)
    os.environ[ort.ENV] = "1" if onnx else "0"
    try:
        t = time.perf_counter()
        embed_images(enc, paths, batch_size=batch_size, precision=precision, workers=workers)
        return len(paths) / (time.perf_counter() - t)
    finally:
        if old is None:
            os.environ.pop(ort.ENV, None)
        else:
            os.environ[ort.ENV] = old


def batch_axis_rates(enc, batches: list[torch.Tensor], repeats: int) -> dict[str, object]:
    """ONNX Runtime on ready batches: free batch axis vs fixed (img/s, best of rounds)."""
    full = [b for b in batches if len(b) == len(batches[0])]
    model = ort.export_onnx(enc, tuple(int(v) for v in full[0].shape[1:]))
    threads = torch.get_num_threads()
    sessions = {
        "free": ort.make_session(model, None, threads),
        "fixed": ort.make_session(model, len(full[0]), threads),
    }
    arrays = [b.contiguous().numpy() for b in full]
    outs = {k: s.run(None, {"x": arrays[0]})[0] for k, s in sessions.items()}  # warm-up
    rates: dict[str, list[float]] = {k: [] for k in sessions}
    for _ in range(repeats):
        for k, sess in sessions.items():
            t = time.perf_counter()
            for a in arrays:
                sess.run(None, {"x": a})
            rates[k].append(len(arrays) * len(arrays[0]) / (time.perf_counter() - t))
    free, fixed = max(rates["free"]), max(rates["fixed"])
    return {
        "onnx_free_axis_img_s": round(free, 2),
        "onnx_fixed_batch_img_s": round(fixed, 2),
        "fixed_over_free": round(fixed / free, 3),
        "fixed_vs_free_max_abs_diff": float(np.abs(outs["fixed"] - outs["free"]).max()),
        "free_all": [round(v, 2) for v in rates["free"]],
        "fixed_all": [round(v, 2) for v in rates["fixed"]],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoder", default="effnet-lite0")
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--precision", default="all", help="fp32, bf16, auto or all (fp32 and bf16)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: default)")
    ap.add_argument("--floor", type=float, default=0.85)
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--strict", action="store_true", help="exit 1 when a ratio is below --floor")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    enc = build_encoder(args.encoder).eval().to(memory_format=torch.channels_last)
    precs = ["fp32", "bf16"] if args.precision == "all" else [args.precision]
    results = []
    with tempfile.TemporaryDirectory(prefix="simview-bench-embed-") as tmp:
        paths = write_crops(Path(tmp), args.n)
        xs = torch.stack([preprocess_image(p, enc.preprocess) for p in paths])
        batches = [
            xs[i : i + args.batch_size].contiguous(memory_format=torch.channels_last)
            for i in range(0, len(xs), args.batch_size)
        ]
        for prec in precs:
            used = resolve_precision(prec, torch.device("cpu"))
            onnx = used == "fp32" and ort.available()
            bare_rate(enc, batches[:1], used)  # warm-up
            pipe_rate(enc, paths[: args.batch_size], used, args.batch_size, args.workers)
            if onnx:  # the export happens here, not in a timed round
                pipe_rate(enc, paths[: args.batch_size], used, args.batch_size, args.workers, True)
            bare, pipe, fast = [], [], []
            for _ in range(args.repeats):  # interleaved, so all see the same machine load
                bare.append(bare_rate(enc, batches, used))
                pipe.append(pipe_rate(enc, paths, used, args.batch_size, args.workers))
                if onnx:
                    fast.append(
                        pipe_rate(enc, paths, used, args.batch_size, args.workers, onnx=True)
                    )
            r = {
                "encoder": enc.name,
                "precision": prec,
                "used": used,
                "n": len(paths),
                "batch_size": args.batch_size,
                "workers": args.workers,
                "threads": torch.get_num_threads(),
                "bare_img_s": round(max(bare), 2),
                "pipeline_img_s": round(max(pipe), 2),
                "ratio": round(max(pipe) / max(bare), 3),
                "bare_all": [round(v, 2) for v in bare],
                "pipeline_all": [round(v, 2) for v in pipe],
                "onnx_img_s": round(max(fast), 2) if fast else None,
                "onnx_speedup": round(max(fast) / max(pipe), 3) if fast else None,
                "onnx_all": [round(v, 2) for v in fast],
            }
            if onnx:
                r |= batch_axis_rates(enc, batches, args.repeats)
            results.append(r)
            ok = "ok" if r["ratio"] >= args.floor else f"BELOW floor {args.floor}"
            print(
                f"{enc.name} {prec}->{used}: bare {r['bare_img_s']:.1f} img/s, "
                f"pipeline {r['pipeline_img_s']:.1f} img/s, ratio {r['ratio']:.3f} ({ok})"
                + (
                    f"; onnx {r['onnx_img_s']:.1f} img/s, {r['onnx_speedup']:.2f}x the pipeline"
                    if fast
                    else ""
                )
            )
            if onnx:
                print(
                    f"  onnx bare model: free batch axis {r['onnx_free_axis_img_s']:.1f} img/s, "
                    f"fixed {r['onnx_fixed_batch_img_s']:.1f} img/s "
                    f"({r['fixed_over_free']:.2f}x; outputs differ by at most "
                    f"{r['fixed_vs_free_max_abs_diff']:.1e})"
                )
    info = {
        "cpu_native_bf16": cpu_has_fast_bf16(),
        "load_avg": os.getloadavg(),
        "results": results,
    }
    print(f"native bf16: {info['cpu_native_bf16']}, load average {info['load_avg']}")
    if args.json:
        args.json.write_text(json.dumps(info, indent=2))
    if args.strict and any(r["ratio"] < args.floor for r in results):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

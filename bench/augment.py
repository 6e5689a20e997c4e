"""Augmentation benchmark: the compiled SimSiam views against the tensor-op reference.

Usage:
    python bench/augment.py [--obs DIR] [--crops 256] [--batch 64] [--rounds 3] [--json OUT]

Both implementations of :class:`simview.train.augment.BatchAugment` draw the same parameters
(``BatchAugment.draw``) and make the views of the same crops, interleaved per batch in this
process: ``reference`` (tensor ops on the whole batch, the implementation before the compiled
pass) and ``compiled`` (one numba pass per image, images split over the torch threads). It
reports wall ms per view for each (drawing the parameters included), their ratio, and the
largest difference between the two (normalised units). Crops: ``--obs DIR``'s (an observation
directory, up to ``--crops`` of them, resized to 224 as fine-tuning loads them), else random
uint8 crops.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from simview.train.augment import AugmentConfig, BatchAugment
from simview.train.data import load_crops, read_observations

MEAN, STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)  # effnet-lite0's normalisation


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--obs", default=None, help="observation directory (default: random crops)")
    p.add_argument("--crops", type=int, default=256)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    if args.obs:
        rows = read_observations(Path(args.obs))[: args.crops]
        crops = load_crops(rows, 224).images
    else:
        g0 = torch.Generator().manual_seed(0)
        crops = torch.randint(0, 256, (args.crops, 3, 224, 224), dtype=torch.uint8, generator=g0)
    aug = BatchAugment(AugmentConfig(size=224), MEAN, STD)
    g = torch.Generator().manual_seed(1)
    wall = {"reference": 0.0, "compiled": 0.0}
    worst = 0.0
    views = 0
    aug._compiled(crops[:2], aug.draw(2, g))  # compile or load the kernel
    with torch.inference_mode():
        for _ in range(args.rounds):
            for s in range(0, len(crops), args.batch):
                x = crops[s : s + args.batch]
                seed = int(torch.randint(0, 2**31, (1,), generator=g))
                out = {}
                for name in wall:
                    t = time.perf_counter()
                    prm = aug.draw(len(x), torch.Generator().manual_seed(seed))
                    out[name] = (aug.reference if name == "reference" else aug._compiled)(x, prm)
                    wall[name] += time.perf_counter() - t
                worst = max(worst, float((out["reference"] - out["compiled"]).abs().max()))
                views += len(x)
    res = {
        "crops": "random" if not args.obs else str(args.obs),
        "views": views,
        "threads": torch.get_num_threads(),
        **{f"ms_per_view_{k}": 1000 * v / views for k, v in wall.items()},
        "ratio": wall["compiled"] / max(wall["reference"], 1e-9),
        "max_abs_difference": worst,
    }
    print(
        f"{views} views of 224x224 on {res['threads']} threads: reference "
        f"{res['ms_per_view_reference']:.2f} ms a view, compiled {res['ms_per_view_compiled']:.2f}"
        f" (x{res['ratio']:.2f}); largest difference {worst:.1e}"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()

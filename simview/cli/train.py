"""CLI for the train stage: ``simview finetune``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this stage's subcommands."""
    p = sub.add_parser(
        "finetune",
        help="fine-tune an encoder on observations (SimSiam + instance classifier)",
        description="SimView §III-B: fine-tune a pretrained encoder on an observation "
        "directory's crops with SimSiam and an instance classifier whose labels are the "
        "semantic map's instance ids. Writes RUN_DIR/simview.pt, usable as "
        "--encoder simview:RUN_DIR/simview.pt.",
    )
    p.add_argument("obs_dir", metavar="OBS_DIR", type=Path, help="observation directory")
    p.add_argument("--out", required=True, type=Path, metavar="RUN_DIR", help="run directory")
    p.add_argument("--encoder", default="effnet-lite0", help="encoder spec (default effnet-lite0)")
    p.add_argument("--weights", type=Path, default=None, help="weights file for the encoder")
    p.add_argument(
        "--preset",
        default="b",
        choices=("a", "b", "c", "d"),
        help="a: all+classifier, b: partial+classifier (SimView, default), c: all, d: partial",
    )
    p.add_argument(
        "--freeze-until",
        default=None,
        help="last frozen stage or block for presets b/d (default: the encoder's: layer3 for "
        "ResNet50, blocks5.2 for effnet-lite0; 'none' trains all; an unknown name lists "
        "the valid ones)",
    )
    p.add_argument("--epochs", type=int, default=100, help="epochs (default 100)")
    p.add_argument("--batch-size", type=int, default=32, help="pairs per step (default 32)")
    p.add_argument("--lr", type=float, default=0.07, help="SGD learning rate (default 0.07)")
    p.add_argument(
        "--cached",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="train from a bank of precomputed frozen-part outputs (default: on for b/d)",
    )
    p.add_argument(
        "--bank-size", type=int, default=8, help="views per crop in the bank (default 8)"
    )
    p.add_argument(
        "--pairs",
        default="same-crop",
        choices=("same-crop", "cross-view"),
        help="two views of one crop (default) or of two observations of one instance",
    )
    p.add_argument(
        "--max-per-instance", type=int, default=None, help="subsample observations per instance"
    )
    p.add_argument(
        "--context",
        action="store_true",
        help="also train on the context crops (explore --context), labelled with their instance",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"), help="device")
    p.add_argument(
        "--precision", default="auto", choices=("auto", "bf16", "fp32"), help="autocast precision"
    )
    p.add_argument(
        "--nproc",
        type=int,
        default=1,
        metavar="N",
        help="data-parallel processes on this machine (DDP: gloo on CPU, NCCL on CUDA; the "
        "global batch stays --batch-size; default 1; under torchrun the ranks come from it; "
        "docs/scale.md)",
    )
    p.add_argument("--resume", action="store_true", help="continue RUN_DIR/checkpoint.pt")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_finetune)


def _finetune(args: argparse.Namespace) -> int:
    # torch-heavy: imported when the command runs, not when the CLI parses its arguments
    from simview.models import EncoderSpec
    from simview.models.device import resolve_device
    from simview.train import FinetuneConfig, finetune

    resolve_device(args.device)  # CUDA asked for and absent: refused before anything is written

    cfg = FinetuneConfig(
        encoder=str(EncoderSpec.parse(args.encoder)),
        weights=args.weights,
        preset=args.preset,
        freeze_until=args.freeze_until,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        pairs=args.pairs,
        cached=args.cached,
        bank_size=args.bank_size,
        max_per_instance=args.max_per_instance,
        context=args.context,
        seed=args.seed,
        precision=args.precision,
        device=args.device,
        progress=not args.no_progress,
    )
    if args.nproc != 1:
        return _finetune_parallel(args, cfg)
    from simview.train.distributed import from_env

    ctx = from_env()  # under torchrun: this process's rank
    out = finetune(args.obs_dir, cfg, args.out, resume=args.resume, ctx=ctx)
    if ctx is None or ctx.main:
        print(out)
    return 0


def _finetune_parallel(args: argparse.Namespace, cfg: Any) -> int:
    import functools

    from simview.io import prepare_out_dir
    from simview.train.data import read_observations
    from simview.train.distributed import check_nproc, launch

    # every bad input is refused here, before any process starts
    check_nproc(args.nproc, cfg.device)
    read_observations(args.obs_dir)
    prepare_out_dir(args.out, reuse=True, what="run directory")
    launch(
        args.nproc,
        cfg.device,
        functools.partial(_rank_main, args.obs_dir, cfg, args.out, args.resume),
    )
    print(args.out / "simview.pt")
    return 0


def _rank_main(obs_dir: Path, cfg: Any, out: Path, resume: bool, ctx: Any) -> None:
    from simview.train import finetune

    finetune(obs_dir, cfg, out, resume=resume, ctx=ctx)

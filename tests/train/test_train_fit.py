import json

import pytest
import torch
from torch import nn

from simview.errors import SimViewError
from simview.train import FinetuneConfig, finetune
from simview.train.augment import AugmentConfig, BatchAugment
from simview.train.cache import build_bank
from simview.train.data import load_crops, read_observations
from simview.train.model import SimViewModel


def _cfg(**kw):
    base = dict(encoder="tiny", epochs=3, batch_size=8, lr=0.05, seed=0, device="cpu")
    base.update(kw)
    return FinetuneConfig(**base)


def _classifier_accuracy(enc, head_sd, obs_dir):
    crops = load_crops(read_observations(obs_dir), enc.preprocess.crop)
    x = BatchAugment(AugmentConfig(size=32), enc.preprocess.mean, enc.preprocess.std).plain(
        crops.images
    )
    cls = nn.Linear(enc.dim, crops.num_classes)
    cls.load_state_dict(head_sd)
    enc.eval()
    with torch.no_grad():
        return float((cls(enc(x)).argmax(1) == crops.labels).float().mean())


@pytest.mark.slow
@pytest.mark.parametrize("cached", [False, True])
def test_tiny_run_raises_training_accuracy_and_exports(encoder_cls, obs_dir, tmp_path, cached):
    enc = encoder_cls()
    torch.manual_seed(0)
    init = SimViewModel(*enc.split("stage1"), feature_dim=16, arch="TinyNet", num_classes=3)
    before = _classifier_accuracy(encoder_cls(), init.classifier.state_dict(), obs_dir)
    out = finetune(obs_dir, _cfg(epochs=25, lr=0.1, cached=cached), tmp_path / "run", encoder=enc)
    ck = torch.load(out, weights_only=True)
    assert ck["format"] == "simview-finetune/1" and ck["base"] == "tiny"
    assert ck["instance_ids"] == [3, 7, 11] and ck["epoch"] == 25
    assert ck["base_weights_sha256"] == "0" * 64
    for key in ("encoder", "projector", "predictor", "classifier", "config"):
        assert ck[key]
    fresh = encoder_cls(seed=123)
    fresh.load_state_dict(ck["encoder"])  # strict: the exported encoder is the base's layout
    after = _classifier_accuracy(fresh, ck["classifier"], obs_dir)
    assert after >= 0.9 and after > before + 0.3, (before, after)
    # Frozen stages are exactly the pretrained ones.
    for k, v in encoder_cls().state_dict().items():
        if k.startswith(("stem.", "stage1.")):
            torch.testing.assert_close(ck["encoder"][k], v, rtol=0, atol=0)
    lines = [json.loads(s) for s in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in lines] == list(range(1, 26))
    assert lines[0]["step"] == 3 and {"loss", "simsiam", "ce", "acc", "lr", "seconds"} <= set(
        lines[0]
    )
    assert lines[-1]["lr"] < lines[0]["lr"] <= 0.1
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["cached"] is cached and summary["freeze_until"] == "stage1"


@pytest.mark.parametrize(
    "cfg_kw", [dict(cached=False), dict(cached=True, pairs="cross-view"), dict(preset="a")]
)
def test_resume_equals_uninterrupted(encoder_cls, obs_dir, tmp_path, cfg_kw):
    cfg = _cfg(**cfg_kw)
    straight = torch.load(
        finetune(obs_dir, cfg, tmp_path / "a", encoder=encoder_cls()), weights_only=True
    )

    def kill(epoch):
        if epoch == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        finetune(obs_dir, cfg, tmp_path / "b", encoder=encoder_cls(), on_epoch_end=kill)
    assert not (tmp_path / "b" / "simview.pt").exists()
    with pytest.raises(SimViewError, match="--resume"):
        finetune(obs_dir, cfg, tmp_path / "b", encoder=encoder_cls())
    with pytest.raises(SimViewError, match="differs in lr"):
        finetune(
            obs_dir,
            _cfg(**{**cfg_kw, "lr": 0.01}),
            tmp_path / "b",
            encoder=encoder_cls(),
            resume=True,
        )
    resumed = torch.load(
        finetune(obs_dir, cfg, tmp_path / "b", encoder=encoder_cls(), resume=True),
        weights_only=True,
    )
    for part in ("encoder", "projector", "predictor", "classifier"):
        if straight[part] is None:
            assert resumed[part] is None
            continue
        for k, v in straight[part].items():
            torch.testing.assert_close(resumed[part][k], v, rtol=0, atol=0, msg=f"{part}.{k}")
    a = (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()
    b = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()
    strip = [{k: v for k, v in json.loads(s).items() if k != "seconds"} for s in a]
    assert strip == [{k: v for k, v in json.loads(s).items() if k != "seconds"} for s in b]


def test_nan_loss_stops_with_a_clear_error(encoder_cls, obs_dir, tmp_path):
    with pytest.raises(SimViewError, match="loss became nan at epoch 1 step 1"):
        finetune(obs_dir, _cfg(), tmp_path / "run", encoder=encoder_cls(nan=True))


def test_bad_inputs(encoder_cls, make_obs, obs_dir, tmp_path):
    one = make_obs(tmp_path / "one", {4: 6})
    with pytest.raises(SimViewError, match="at least two instances"):
        finetune(one, _cfg(), tmp_path / "r1", encoder=encoder_cls())
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SimViewError, match="cannot write to run directory"):
        finetune(obs_dir, _cfg(), blocker / "run", encoder=encoder_cls())
    with pytest.raises(SimViewError, match="not a split point"):
        finetune(obs_dir, _cfg(freeze_until="layer9"), tmp_path / "r2", encoder=encoder_cls())
    with pytest.raises(SimViewError, match="needs a frozen part"):
        _cfg(preset="c", cached=True)
    with pytest.raises(SimViewError, match="preset"):
        _cfg(preset="z")
    with pytest.raises(SimViewError, match="epochs"):
        _cfg(epochs=0)


def test_config_round_trip():
    cfg = _cfg(weights=None, max_per_instance=5, pairs="cross-view")
    assert FinetuneConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert _cfg(preset="b").use_cache and not _cfg(preset="a").use_cache
    assert not _cfg(preset="d", cached=False).use_cache


def test_bank_is_seeded_and_draws_distinct_entries(encoder_cls, obs_dir):
    enc = encoder_cls()
    frozen, _ = enc.split("stage1")
    frozen.eval()
    crops = load_crops(read_observations(obs_dir), 32)
    aug = BatchAugment(AugmentConfig(size=32), (0.5,) * 3, (0.25,) * 3)
    kw = dict(size=4, device=torch.device("cpu"), batch_size=10)
    a = build_bank(crops.images, frozen, aug, g=torch.Generator().manual_seed(3), **kw)
    b = build_bank(crops.images, frozen, aug, g=torch.Generator().manual_seed(3), **kw)
    assert a.feats.shape == (24, 4, 16, 8, 8)
    torch.testing.assert_close(a.feats, b.feats, rtol=0, atol=0)
    # Entry (i, j) is the frozen part of a view of crop i: recompute view 0 of crop 0..9.
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():
        ref = frozen(aug(crops.images[:10], g))
    torch.testing.assert_close(a.feats[:10, 0].float(), ref, atol=2e-3, rtol=1e-3)
    idx = torch.arange(24).repeat(20)
    v1, v2 = a.draw(idx, idx, torch.Generator().manual_seed(0), torch.float32)
    assert not (v1 == v2).flatten(1).all(1).any()
    with pytest.raises(SimViewError, match="GiB"):
        build_bank(crops.images, frozen, aug, g=torch.Generator(), max_bytes=1000, **kw)


def test_unknown_freeze_point_lists_each_valid_point_once(obs_dir, tmp_path):
    from simview.models import build_encoder

    enc = build_encoder("effnet-lite0", load=False)
    with pytest.raises(SimViewError, match="not a split point") as e:
        finetune(obs_dir, _cfg(freeze_until="blocks5.9"), tmp_path / "r", encoder=enc)
    listed = str(e.value).split("choose one of ")[1].split(", ")
    assert listed == list(enc.freeze_points)
    assert "blocks5.2" in listed and listed.count("none") == 1


@pytest.mark.parametrize(
    "damage",
    ["truncated", "not-torch", "other-format", "missing-entries", "wrong-model"],
)
def test_resume_refuses_a_bad_checkpoint_with_one_line(encoder_cls, obs_dir, tmp_path, damage):
    cfg = _cfg(epochs=2)

    def kill(epoch):
        raise KeyboardInterrupt

    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        finetune(obs_dir, cfg, run, encoder=encoder_cls(), on_epoch_end=kill)
    ckpt = run / "checkpoint.pt"
    state = torch.load(ckpt, weights_only=True)
    if damage == "truncated":
        ckpt.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])
    elif damage == "not-torch":
        ckpt.write_text("hello")
    elif damage == "other-format":
        torch.save({**state, "format": "someone-else/3"}, ckpt)
    elif damage == "missing-entries":
        torch.save({k: v for k, v in state.items() if k != "optimizer"}, ckpt)
    else:
        model = {k: torch.zeros(1) for k in state["model"]}
        torch.save({**state, "model": model}, ckpt)
    with pytest.raises(SimViewError, match="cannot resume") as e:
        finetune(obs_dir, cfg, run, encoder=encoder_cls(), resume=True)
    assert "\n" not in str(e.value)

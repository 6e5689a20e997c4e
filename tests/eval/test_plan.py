import pytest

from simview.errors import SimViewError
from simview.eval.config import KEYPOINT_LABEL, EvalConfig
from simview.eval.plan import (
    checkpoint_of,
    checkpoint_spec,
    plan_methods,
    plan_nav_methods,
    plan_verify_rows,
)


def test_checkpoint_specs_round_trip(tmp_path):
    ckpt = tmp_path / "simview.pt"
    assert checkpoint_spec(ckpt) == f"simview:{ckpt.resolve()}"
    assert checkpoint_of(checkpoint_spec(ckpt)) == ckpt.resolve()
    assert checkpoint_of("effnet-lite0") is None


def test_every_listed_encoder_gets_a_row(tmp_path, monkeypatch):
    monkeypatch.setenv("SIMVIEW_WEIGHTS", str(tmp_path / "no-weights"))
    ckpt = tmp_path / "mine.pt"
    ckpt.write_bytes(b"")
    cfg = EvalConfig(
        encoders=("effnet-lite0", "dinov2-vitb14", f"simview:{ckpt}", "simview:/no/such.pt"),
        run_encoders=("effnet-lite0", "dinov2-vitb14"),
    )
    plans = plan_methods(cfg)
    by = {p.key: p for p in plans}
    assert [p.kind for p in plans] == ["pretrained"] * 2 + ["checkpoint"] * 2 + ["simview"]
    assert by["effnet-lite0"].status == "ok" and by["effnet-lite0"].arch == "EfficientNet-Lite0"
    assert by["dinov2-vitb14"].status == "missing"
    assert "dinov2_vitb14_pretrain.pth" in by["dinov2-vitb14"].note
    assert by["ckpt-mine"].status == "ok" and by["ckpt-mine"].spec == f"simview:{ckpt.resolve()}"
    assert by["ckpt-such"].status == "missing" and "/no/such.pt" in by["ckpt-such"].note
    # SimView is fine-tuned from every run encoder whose weights are present
    assert by["simview-effnet-lite0-b"].label == "SimView (effnet-lite0, preset b)"
    skipped = plan_methods(EvalConfig(encoders=("effnet-lite0",), run_encoders=()))
    assert skipped[0].status == "skipped" and [p.kind for p in skipped] == ["pretrained"]


def test_unknown_names_are_one_clear_error():
    with pytest.raises(SimViewError, match="unknown encoder 'nope'"):
        plan_methods(EvalConfig(encoders=("nope",)))
    cfg = EvalConfig(encoders=("effnet-lite0",)).replace(finetune={"backbones": ("nope",)})
    with pytest.raises(SimViewError, match="unknown backbone 'nope'"):
        plan_methods(cfg)


def test_verify_rows_and_navigation_methods():
    cfg = EvalConfig(encoders=("effnet-lite0",))
    run = [p for p in plan_methods(cfg) if p.status == "ok"]
    assert plan_verify_rows(cfg, run) == [] and plan_nav_methods(cfg, run) == []
    on = cfg.replace(verify={"enabled": True}, nav={"enabled": True})
    rows = plan_verify_rows(on, run)
    assert [r.key for r in rows] == [
        "effnet-lite0+verify",
        "simview-effnet-lite0-b+verify",
        "keypoints",
    ]
    assert rows[-1].label == KEYPOINT_LABEL and rows[-1].base_key == "simview-effnet-lite0-b"
    assert all(r.arch.endswith("ALIKED + LightGlue") for r in rows)
    only = plan_verify_rows(on.replace(verify={"rows": ("keypoints",)}), run)
    assert [r.kind for r in only] == ["keypoints"]
    nav = plan_nav_methods(on, run)
    assert [(n.key, n.verify) for n in nav] == [
        ("effnet-lite0", False),
        ("simview-effnet-lite0-b", False),
        ("simview-effnet-lite0-b+verify", True),
    ]
    assert not any(n.verify for n in plan_nav_methods(on.replace(verify={"enabled": False}), run))

import torch

from simview.cli.main import main
from simview.train import fit


def test_finetune_cli(monkeypatch, encoder_cls, obs_dir, make_obs, tmp_path, capsys):
    seen = {}

    def fake_build(cfg):
        seen["cfg"] = cfg
        return encoder_cls()

    monkeypatch.setattr(fit, "_build_encoder", fake_build)
    rc = main(
        [
            "finetune",
            str(obs_dir),
            "--out",
            str(tmp_path / "run"),
            "--encoder",
            "tiny",
            "--epochs",
            "2",
            "--batch-size",
            "8",
            "--no-cached",
            "--pairs",
            "cross-view",
            "--max-per-instance",
            "5",
            "--seed",
            "3",
            "--no-progress",
            "--device",
            "cpu",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out.strip()
    assert out.endswith("simview.pt")
    cfg = seen["cfg"]
    assert (cfg.epochs, cfg.cached, cfg.pairs, cfg.max_per_instance, cfg.seed, cfg.preset) == (
        2,
        False,
        "cross-view",
        5,
        3,
        "b",
    )
    ck = torch.load(out, weights_only=True)
    assert ck["config"]["max_per_instance"] == 5

    one = make_obs(tmp_path / "one", {2: 4})
    rc = main(["finetune", str(one), "--out", str(tmp_path / "r2"), "--encoder", "tiny"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "at least two instances" in err

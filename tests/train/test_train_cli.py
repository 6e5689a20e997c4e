import torch

from simview.cli.main import main
from simview.train import fit


def test_finetune_cli(monkeypatch, encoder_cls, obs_dir, make_obs, tmp_path, capsys):
    seen = {}

    def fake_build(spec, *, weights=None):
        seen["spec"], seen["weights"] = spec, weights
        return encoder_cls()

    monkeypatch.setattr(fit, "build_encoder", fake_build)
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
    assert seen == {"spec": "tiny", "weights": None}
    cfg = torch.load(out, weights_only=True)["config"]
    keys = ("epochs", "cached", "pairs", "max_per_instance", "seed", "preset", "encoder")
    assert [cfg[k] for k in keys] == [2, False, "cross-view", 5, 3, "b", "tiny"]

    one = make_obs(tmp_path / "one", {2: 4})
    rc = main(["finetune", str(one), "--out", str(tmp_path / "r2"), "--encoder", "tiny"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "at least two instances" in err

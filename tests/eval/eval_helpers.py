"""Settings shared by the tiny end-to-end evaluation tests."""

#: EvalConfig.replace changes that make an end-to-end run take seconds on the tiny home.
TINY = dict(
    encoders=("effnet-lite0", "dinov2-vitb14"),
    trials=2,
    queries=dict(per_trial=2, pool=3),
    explore=dict(spacing=1.2, headings=4, size=(160, 120)),
    finetune=dict(epochs=1, batch_size=4, max_per_instance=4, bank_size=1),
    figure_queries=2,
    ari=dict(n_init=2),
)

#: The tiny run with verification and navigation: one encoder, no ARI.
TINY_VN = {
    **TINY,
    "encoders": ("effnet-lite0",),
    "ari": dict(n_init=2, presets=(), pretrained=False),
}
#: Verification and navigation, small.
VERIFY_NAV = dict(
    verify=dict(enabled=True, queries_per_instance=1), nav=dict(enabled=True, per_instance=2)
)


def fake_obs_dir(d, scene_dir=None):
    """A one-row observation directory (no crops), optionally naming a scene directory."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    d.mkdir(parents=True)
    pq.write_table(
        pa.table({"obs_id": [0], "instance_id": [1], "crop": ["crops/a.png"]}),
        d / "observations.parquet",
    )
    (d / "instances.json").write_text(
        json.dumps({"scene": "x", "scene_dir": scene_dir, "instances": []})
    )
    return d

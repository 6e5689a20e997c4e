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


def array_memory(vectors, instance_id, categories):
    """A Memory straight from arrays (rows already sorted by instance id; obs_id = row)."""
    import numpy as np

    from simview.memory.store import FORMAT_VERSION, InstanceRecord, Memory, MemoryHeader, Source

    v = np.asarray(vectors, np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    iid = np.asarray(instance_id, np.int32)
    n, d = v.shape
    ids = sorted(set(iid.tolist()))
    header = MemoryHeader(
        encoder="fake",
        encoder_spec="fake",
        weights=None,
        weights_sha256="0" * 64,
        preprocess={},
        dim=d,
        dtype="float32",
        count=n,
        n_instances=len(ids),
        sources=(Source("/nowhere", "s", None, None, n, 0),),
        format_version=FORMAT_VERSION,
    )
    instances = {
        i: InstanceRecord(i, categories[i], 0, None, None, None, int((iid == i).sum())) for i in ids
    }
    rows = np.arange(n, dtype=np.int64)
    crops = np.asarray([f"/crops/{k}.png" for k in range(n)], object)
    return Memory(header, v, rows, iid, crops, np.zeros(n, np.int32), rows, instances)

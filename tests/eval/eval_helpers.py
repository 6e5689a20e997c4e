"""Settings shared by the tiny end-to-end evaluation tests."""

#: EvalConfig overrides that make an end-to-end run take seconds on the tiny home.
TINY = dict(
    encoders=("effnet-lite0", "dinov2-vitb14"),
    trials=2,
    queries_per_instance=2,
    query_pool=3,
    explore_spacing=1.2,
    explore_headings=4,
    explore_size=(160, 120),
    epochs=1,
    batch_size=4,
    max_per_instance=4,
    bank_size=1,
    figure_queries=2,
    ari_n_init=2,
)

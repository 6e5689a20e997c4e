"""Navigation on the free-space grid: shortest paths, episodes, success and SPL."""

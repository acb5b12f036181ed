"""The pipeline over the studies: ``reproduce`` (every step of the paper in order), the
report that gathers the studies' results, and the demo."""

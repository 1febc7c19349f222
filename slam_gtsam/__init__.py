"""slam_gtsam: the reference side — the same datasets solved as GTSAM factor graphs.

Imports only the dataset schema (`native.dataset`) from `native`, never its math.
"""

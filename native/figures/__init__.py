"""Presentation of native's results: figures (matplotlib) and summary tables.

`plots` (estimate over ground truth, factor spy), `convergence` (cost per iteration, before and
after), `pose_graph` (a pose graph's estimate), `summary` (timing and error tables). Nothing is
imported here, so that the math never loads matplotlib.
"""

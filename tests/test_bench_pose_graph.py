"""compare.bench.pose_graph: one end-to-end run per side, in this process, on intel-freiburg."""

from __future__ import annotations

import pytest
from public_data import data_path

from compare.bench.pose_graph import _run


@pytest.mark.parametrize(
    ("backend", "variant"), [("native", "cholmod"), ("gtsam", "colamd"), ("gtsam_loader", "colamd")]
)
def test_each_side_reaches_the_reference_chi2(backend: str, variant: str) -> None:
    path = data_path("intel-freiburg.g2o")
    run = _run(("intel-freiburg.g2o", str(path), backend, variant, 30))
    assert run["converged"] is True
    assert abs(float(run["cost"]) - 359.97253) <= 1e-6 * 359.97253  # type: ignore[arg-type]
    assert 0.0 < float(run["read"]) <= float(run["total"])  # type: ignore[arg-type]
    assert int(run["iterations"]) >= 1  # type: ignore[call-overload]

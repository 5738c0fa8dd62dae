"""The bench's side-by-side with do-mpc (optional extra ``[compare]``): same problem, same optimum.

do-mpc is an independent implementation of the discretised MPC problem (its own collocation
and NLP, solved by IPOPT); ours is fatrop on :class:`CollocationProblem`. Both at tolerances
of ~1e-10 on O(1) scaled objectives, their optimal costs must agree to 1e-6 relative (the
issue's bound); measured ~1e-11.
"""

from __future__ import annotations

import pytest

from graspsim import bench, dompc
from graspsim.presets import Scenario


def test_skips_cleanly_without_do_mpc(monkeypatch):
    monkeypatch.setattr(dompc, "available", lambda: False)
    out = bench.do_mpc_comparison(Scenario(reference_spec=bench.QUICK_REFERENCE), n_problems=2)
    assert set(out) == {"do_mpc"} and "not installed" in out["do_mpc"]["skipped"]


@pytest.mark.skipif(not dompc.available(), reason="do-mpc is not installed (pip install '.[compare]')")
def test_do_mpc_reaches_our_optimum():
    out = bench.do_mpc_comparison(Scenario(reference_spec=bench.QUICK_REFERENCE), n_problems=3)["do_mpc"]
    assert out["version"] == "5.1.2"
    assert out["cost_rel_diff_max"] <= 1e-6 and out["costs_agree"]
    assert out["plan_max_abs_diff_N"] < 1e-6  # the same held forces (IPOPT and fatrop at ~1e-10)
    assert out["first_objective"]["graspsim"] > 0

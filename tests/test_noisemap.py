"""Statistics of the map: intervals, win fractions, the paired test, the claims, level parsing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspsim.errors import ConfigError
from graspsim.experiments import grammar, noisemap, stats


def test_t_interval_against_hand_computation():
    # [1, 2, 3]: mean 2, s = 1. For 2 degrees of freedom the t quantile is closed-form,
    # t_p = (2p - 1) sqrt(2 / (4 p (1 - p))), = 4.3027 at p = 0.975; half width t / sqrt(3).
    p = 0.975
    t975 = (2 * p - 1) * math.sqrt(2 / (4 * p * (1 - p)))
    iv = stats.mean_interval([1.0, 2.0, 3.0])
    assert iv.mean == 2.0
    assert iv.half_width == pytest.approx(t975 / math.sqrt(3), rel=1e-12)  # scipy's quantile to round-off
    one = stats.mean_interval([5.0])
    assert one.mean == 5.0 and math.isnan(one.low) and one.n == 1
    div = stats.mean_interval([1.0, math.inf])
    assert div.mean == math.inf and div.n_inf == 1  # a diverged seed is reported, never averaged away


def test_wilcoxon_exact_p_and_inf():
    # 10 distinct positive differences: exact two-sided p = 2 / 2^10
    a = np.arange(10.0)
    b = a + np.arange(1.0, 11.0)
    t = stats.paired_test(a, b)
    assert t.p_value == pytest.approx(2 / 1024, rel=1e-12) and t.significant
    # A diverged runner-up counts as the largest difference, not a NaN.
    b2 = b.copy()
    b2[0] = math.inf
    assert stats.paired_test(a, b2).p_value == pytest.approx(2 / 1024, rel=1e-12)
    # 5 seeds can never be significant at 0.05 (min p = 2/32)
    assert not stats.paired_test(a[:5], b[:5]).significant


def test_win_fractions_share_ties():
    w = stats.win_fractions({"a": [1, 3, 2], "b": [2, 1, 2]})
    assert w == {"a": 0.5, "b": 0.5}


def test_parse_levels():
    assert grammar.parse_levels("0:10:11", "--input-noise") == tuple(float(i) for i in range(11))
    assert grammar.parse_levels("0,2.5,5", "x") == (0.0, 2.5, 5.0)
    assert grammar.parse_levels("0:1:4", "x") == (0.0, round(1 / 3, 9), round(2 / 3, 9), 1.0)
    for bad in ("0:10", "10:0:3", "a", "-1,2", "0:10:0"):
        with pytest.raises(ConfigError):
            grammar.parse_levels(bad, "--input-noise")


def _rows(winner_of, inputs, outputs, seeds=8, names=("pid", "fldb", "olopt", "mpc")):
    """Synthetic rows: in each cell the chosen controller has J = 1 + small seed jitter, the others 2 + jitter."""
    rng = np.random.default_rng(0)
    rows = []
    for i in inputs:
        for o in outputs:
            w = winner_of(i, o)
            for s in range(seeds):
                for n in names:
                    j = (1.0 if n == w else 2.0) + 0.01 * rng.random()
                    rows.append({"controller": n, "input_noise": i, "output_noise": o, "seed": s,
                                 "J_measured": j, "status": "ok"})
    return rows


def test_claims_hold_on_a_paper_like_map_and_fail_on_another():
    ins, outs = (0.0, 5.0, 10.0), (0.0, 5.0, 10.0)
    names = ("pid", "fldb", "olopt", "mpc")

    def paper_like(i, o):
        return "olopt" if i == 0 else ("fldb" if (i == 10 and o == 0) else "mpc")

    cells = noisemap.summarize(_rows(paper_like, ins, outs), names, noisemap.cells_of(ins, outs))
    assert all(c["significant"] for c in cells)  # 8 seeds, winner always better: p = 2/256
    assert cells[0]["win_probability"]["olopt"] == 1.0
    claims = noisemap.paper_claims(cells, names)
    assert all(c["holds"] for c in claims.values()), claims

    cells = noisemap.summarize(_rows(lambda i, o: "pid", ins, outs), names, noisemap.cells_of(ins, outs))
    claims = noisemap.paper_claims(cells, names)
    assert not any(c["holds"] for c in claims.values())
    # without MPC in the sweep its claims are not evaluated (None), not failed
    sub = noisemap.summarize(_rows(lambda i, o: "pid", ins, outs, names=("pid", "fldb")), ("pid", "fldb"),
                             noisemap.cells_of(ins, outs))
    assert noisemap.paper_claims(sub, ("pid", "fldb"))["mpc_best_over_widest_range"]["holds"] is None


def test_near_test_exact_one_sided_p_and_ratio():
    """Within 10 % of the best: the ratio of means, and the one-sided Wilcoxon signed-rank test of
    1.1 J_best - J_candidate > 0. With all 10 differences positive the exact null puts p at
    2^-10 (one sign pattern of 1024); all negative gives p = 1; a diverged run (inf) is the most
    negative difference, so it can never count as near."""
    rng = np.random.default_rng(3)
    best = rng.uniform(1.0, 2.0, 10)
    near = stats.near_test(1.05 * best, best, names=("a", "b"))
    assert near.ratio == pytest.approx(1.05, rel=1e-12) and near.within
    assert near.p_value == pytest.approx(2.0**-10, rel=1e-12) and near.significant
    far = stats.near_test(1.2 * best, best, names=("a", "b"))
    assert not far.within and far.p_value == pytest.approx(1.0) and not far.significant
    diverged = stats.near_test(np.r_[best[:9], math.inf], best, names=("a", "b"))
    assert diverged.ratio == math.inf and not diverged.within
    # Two controllers with the same J on every seed (a tie, not the best compared with itself):
    # every difference is (factor - 1) J_best > 0, so p is again the single all-positive pattern.
    tie = stats.near_test(best.copy(), best, names=("a", "b"))
    assert tie.ratio == pytest.approx(1.0, rel=1e-12) and tie.within
    assert tie.p_value == pytest.approx(2.0**-10, rel=1e-12) and tie.significant
    # A tie with factor 1 leaves no nonzero difference: nothing is shown, p = 1.
    flat = stats.near_test(best.copy(), best, factor=1.0, names=("a", "b"))
    assert flat.p_value == 1.0 and not flat.significant


def _exact_signed_rank_p_greater(d):
    """P(W+ >= w) under the exact null of the signed-rank test, by enumerating every sign
    pattern of the ranks (an independent count: no scipy). ``d`` has no zeros and no ties."""
    d = np.asarray(d, dtype=float)
    ranks = np.argsort(np.argsort(np.abs(d))) + 1.0
    w = ranks[d > 0].sum()
    n = d.size
    signs = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1  # every +/- pattern
    w_null = signs @ ranks
    return float(np.mean(w_null >= w - 1e-9))


def test_near_test_p_equals_the_enumerated_exact_null_on_mixed_signs():
    """Mixed signs: the candidate is sometimes above, sometimes below 1.1 J_best. The p-value is
    compared with a count over all 2^10 sign patterns (exact: only round-off tolerance)."""
    rng = np.random.default_rng(11)
    best = rng.uniform(1.0, 2.0, 10)
    cand = best * rng.uniform(0.9, 1.25, 10)  # both sides of the 10 % line
    d = 1.1 * best - cand
    assert (d > 0).any() and (d < 0).any() and len(set(np.abs(d).round(12))) == 10
    want = _exact_signed_rank_p_greater(d)
    assert 0.0 < want < 1.0
    got = stats.near_test(cand, best, names=("a", "b"))
    assert got.p_value == pytest.approx(want, rel=1e-9)
    assert got.significant == (want < stats.ALPHA)
    assert got.ratio == pytest.approx(cand.mean() / best.mean(), rel=1e-12)
    # Swap the roles of a few seeds: the count changes, and so must the test's p.
    cand2 = cand.copy()
    cand2[np.argsort(d)[-3:]] *= 1.3  # the three most comfortable seeds now fall outside
    d2 = 1.1 * best - cand2
    want2 = _exact_signed_rank_p_greater(d2)
    assert want2 > want
    assert stats.near_test(cand2, best, names=("a", "b")).p_value == pytest.approx(want2, rel=1e-9)


def test_cell_near_best_equals_scipy_on_the_raw_per_seed_j():
    """A map cell's near-best p-values, recomputed from the raw per-seed J with scipy.stats:
    the one-sided signed-rank test of 1.1 J_best - J_c, and the two-sided paired test of the
    runner-up against the winner (exact null for n <= 50: round-off tolerance)."""
    from scipy import stats as sps

    rng = np.random.default_rng(5)
    seeds = list(range(12))
    base = rng.uniform(1.0, 2.0, len(seeds))
    raw = {"a": base, "b": base * rng.uniform(0.97, 1.2, len(seeds)), "c": base * rng.uniform(1.05, 1.6, len(seeds))}
    per = {k: {s: float(v[s]) for s in seeds} for k, v in raw.items()}
    cell = noisemap.cell_statistics(per, ["a", "b", "c"])
    means = {k: v.mean() for k, v in raw.items()}
    best = min(means, key=means.get)
    assert cell["winner"] == best
    for c in ("a", "b", "c"):
        if c == best:
            continue
        d = noisemap.NEAR_FACTOR * raw[best] - raw[c]
        want = sps.wilcoxon(d, alternative="greater", method="exact").pvalue
        assert cell["near_best"][c]["p_value"] == pytest.approx(want, rel=1e-9), c
        assert cell["near_best"][c]["ratio"] == pytest.approx(means[c] / means[best], rel=1e-12)
    runner = sorted(means, key=means.get)[1]
    want = sps.wilcoxon(raw[runner] - raw[best], alternative="two-sided", method="exact").pvalue
    assert cell["runner_up"] == runner and cell["p_value"] == pytest.approx(want, rel=1e-9)


def test_coverage_counts_the_cells_a_controller_is_near_the_best_in():
    seeds = range(10)
    cells = []
    for i, factor in enumerate((1.0, 1.05, 1.3)):  # b against a: equal, 5 % worse, 30 % worse
        per = {"a": {s: 1.0 + 0.1 * s for s in seeds}, "b": {s: factor * (1.0 + 0.1 * s) for s in seeds}}
        cells.append({"input_noise": float(i), "output_noise": 0.0,
                      **noisemap.cell_statistics(per, ["a", "b"])})
    cov = noisemap.coverage(cells, ["a", "b"])
    assert cov["a"]["within"] == 3 and cov["a"]["everywhere"]
    assert cov["b"]["within"] == 2 and not cov["b"]["everywhere"]
    assert cov["b"]["missed"] == [{"input_noise": 2.0, "output_noise": 0.0, "best": "a",
                                   "ratio": pytest.approx(1.3)}]

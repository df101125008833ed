"""The summary reducer (RunSummary on the compiled row rule) against closed forms and itself in chunks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labc.analysis.metrics import SETTLING_FRACTION, RunSummary, settling_time


def test_exponential_decay_settles_where_the_closed_form_says():
    # e(t) = e0 exp(-t) peaks at t = 0; it enters the 2 % band for good at t = ln(1 / 0.02) = ln 50,
    # the absolute band 1e-3 at ln(e0 / 1e-3). The settling time is the first grid time past those.
    t = np.linspace(0.0, 20.0, 20001)
    e0 = 0.5
    e = e0 * np.exp(-t)
    s = RunSummary(("e",), ("e",), (), (), (), 1e-3)
    s.update({"t": t, "e": e})
    r = s.result(True)
    band_time = math.log(1 / SETTLING_FRACTION)
    abs_time = math.log(e0 / 1e-3)
    assert r["settling_time_e"] == t[np.searchsorted(t, band_time, side="right")]
    assert r["settling_time"] == t[np.searchsorted(t, abs_time, side="right")]
    assert r["final_abs_e"] == pytest.approx(e0 * math.exp(-20.0), rel=1e-12)
    assert r["converged"] is True
    assert settling_time(t, e) == r["settling_time"]


def test_peaks_minima_and_non_finite_values():
    t = np.arange(5.0)
    u = np.array([1.0, -7.0, np.inf, 3.0, np.nan])
    d = np.array([4.0, -0.5, np.nan, 2.0, 1.0])
    s = RunSummary((), (), ("u",), ("d",), (), 1e-3)
    s.update({"t": t, "u": u, "d": d})
    r = s.result(True)
    assert r["peak_abs_u"] == 7.0  # inf and NaN are left out of the peak
    assert r["min_abs_d"] == 0.5
    assert r["t_end"] == 4.0 and r["samples"] == 5


def test_a_non_finite_error_never_settles_before_it():
    t = np.arange(6.0)
    e = np.array([1.0, 1e-9, np.nan, 1e-9, 1e-9, 1e-9])
    s = RunSummary(("e",), (), (), (), (), 1e-3)
    s.update({"t": t, "e": e})
    assert s.result(True)["settling_time_e"] == 3.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chunks_rows_and_members_agree(seed):
    """One chunk, row by row, random chunks, and each member alone: the same metrics, bit for bit."""
    rng = np.random.default_rng(seed)
    B, k = 12, 400
    names = ("e1", "e2", "x1", "x2", "u", "d")
    decay = np.exp(-np.linspace(0, 6, k))[:, None]
    sig = {n: np.cumsum(rng.standard_normal((k, B)), 0) * decay * 0.01 for n in names}
    sig["e1"][rng.integers(0, k), rng.integers(0, B)] = np.nan
    sig["t"] = np.linspace(0.0, 40.0, k)
    cuts = np.sort(rng.choice(np.arange(1, k), 5, replace=False))
    stop = rng.choice(np.concatenate([cuts, [k]]), B)  # each member stops at a chunk boundary
    completed = rng.random(B) < 0.7

    def run(chunks):
        s = RunSummary(("e1", "e2"), ("x1", "x2"), ("u",), ("d",), (B,), 1e-3)
        i = 0
        for c in chunks:
            s.update({n: v[i:i + c] for n, v in sig.items()}, active=i < stop)
            i += c
        return s.result(completed)

    whole_rows = run([1] * k)
    random_chunks = run(list(np.diff(np.concatenate([[0], cuts, [k]]))))
    for key in whole_rows:
        np.testing.assert_array_equal(random_chunks[key], whole_rows[key], err_msg=key)
    for b in range(B):
        single = RunSummary(("e1", "e2"), ("x1", "x2"), ("u",), ("d",), (), 1e-3)
        single.update({n: v[:stop[b], b] if n != "t" else v[:stop[b]] for n, v in sig.items()})
        one = single.result(bool(completed[b]))
        for key, value in one.items():
            expected = whole_rows[key][b]
            if value is None:
                assert np.isnan(expected), key
            else:
                assert value == expected, key

"""Pin the papers' published figures (docs/reproduction.md)."""

import numpy as np
import pytest

from host.analysis import reproduce as rp


def test_seed000_ackermann_gains_to_printed_digits():
    s = rp.seed000()
    # F = 74.698 th + 16.587 thd + 10.194 x + 9.1743 xd  ->  u = -K x with K < 0
    assert [round(float(k), d) for k, d in zip(s["K"], (3, 4, 3, 3))] == [-10.194, -9.1743, -74.698, -16.587]
    # with the poles exactly as printed (1.732): within 1e-3 of the paper
    assert s["K_printed_poles"] == pytest.approx([-10.193, -9.174, -74.697, -16.587], abs=6e-4)
    assert np.allclose(s["K_bass_gura"], s["K"])
    assert np.allclose(s["closed_loop"], sorted(rp.SEED000_POLES, key=lambda c: (c.real, c.imag)), atol=1e-8)
    assert sorted(abs(p.real) for p in s["open_loop"])[-1] == pytest.approx(4.539, abs=1e-3)


def test_seed001_lqr_gains_and_eigenvalues():
    s = rp.seed001()
    assert np.round(s["K_native"], 4).tolist() == [-1.0000, 37.3134, -2.4280, 9.2684]
    # paper prints -0.9999, 37.3140, -2.4279, 9.26838
    assert s["K_native"] == pytest.approx(rp.SEED001_PAPER_K_NATIVE, abs=1e-3)
    ev = s["closed_loop"]
    assert [round(p.real, 3) for p in ev] == [-4.720, -3.502, -0.708, -0.708]
    assert sorted(round(abs(p.imag), 3) for p in ev)[-1] == 0.482
    # eq. 50, G' = A - B K in the paper's order
    assert s["G"][2] == pytest.approx([0.756, -27.9349, 1.8357, -7.0073], abs=2e-3)
    assert s["G"][3] == pytest.approx([1.2369, -29.6705, 3.0033, -11.4728], abs=2e-3)
    # K in our order: (x, xdot, theta, thetadot) with theta = -phi
    assert s["K"] == pytest.approx([-1.0, -2.4280, -37.3134, -9.2684], abs=1e-3)


def test_seed002_what_reproduces_and_what_does_not():
    s = rp.seed002()
    ol = sorted(p.real for p in s["open_loop"])
    assert ol == pytest.approx([-1.3356, -0.0480, 0.0, 1.3356], abs=2e-4)
    # the paper's {0, 2.8385, -2.8387, -0.0470} do not follow from Table I
    assert abs(ol[-1] - 2.8385) > 1.0
    # the paper's desired poles are placeable on the Table I model, but not with its K
    assert np.allclose(s["cl_with_place"], sorted(rp.SEED002_PAPER_DESIRED, key=lambda c: (c.real, c.imag)), atol=1e-8)
    assert not np.allclose(s["K_place"], rp.SEED002_PAPER_K, rtol=0.5)
    # the reported K stabilises the model in no state order and sign
    search = s["search"]
    assert search["tried"] == 384 and search["best_max_real"] > 0.5
    assert max(p.real for p in s["cl_with_reported_K"]) > 0
    # the chosen pair is very lightly damped
    p = rp.SEED002_PAPER_DESIRED[1]
    assert -p.real / abs(p) == pytest.approx(0.041, abs=1e-3)
    assert s["effective_length"] == pytest.approx(5.49, abs=0.01)


def test_markdown_table_has_all_rows():
    md = rp.markdown()
    assert md.count("\n| 000 |") == 8 and md.count("\n| 001 |") == 8 and md.count("\n| 002 |") == 13

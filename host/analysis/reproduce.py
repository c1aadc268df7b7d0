"""Reproduce the papers' published figures (``pendulum reproduce``).

Each row: what the paper prints, what we compute, the difference.  The
commands that produce our values are listed with the rows; tests/test_reproduction.py
pins the same numbers.
"""

from __future__ import annotations

import itertools

import numpy as np

from host.gains import ackermann, bass_gura, lqr, place, sort_poles
from host.model.catalog import load_model
from host.model.plant import gain_to_native

SEED000_POLES_PRINTED = [-1 + 1.732j, -1 - 1.732j, -5, -5]
# -1 +- j1.732 is -1 +- j sqrt(3) (wn = 2, zeta = 0.5) rounded; with sqrt(3) every printed digit matches.
SEED000_POLES = [-1 + 3**0.5 * 1j, -1 - 3**0.5 * 1j, -5, -5]
SEED000_PAPER_K = [-10.194, -9.1743, -74.698, -16.587]  # F = 74.698 th + 16.587 thd + 10.194 x + 9.1743 xd
SEED001_PAPER_K_NATIVE = [-0.9999, 37.3140, -2.4279, 9.26838]
SEED001_PAPER_EIG = [-4.7196, -3.5017, -0.7078 + 0.4821j, -0.7078 - 0.4821j]
SEED002_PAPER_OPEN_LOOP = [0.0, 2.8385, -2.8387, -0.0470]
SEED002_PAPER_DESIRED = [-2.857, -0.1777 + 4.3068j, -0.1777 - 4.3068j, -0.5347]
SEED002_PAPER_K = [-4.47, -1.58, 10.00, 22.50]


def seed000():
    m = load_model("seed000")
    A, B = m.linearise()
    K = ackermann(A, B, SEED000_POLES)
    Kbg = bass_gura(A, B, SEED000_POLES)
    Kpr = ackermann(A, B, SEED000_POLES_PRINTED)
    return {
        "model": m,
        "A": A,
        "B": B,
        "K": K.ravel(),
        "K_bass_gura": Kbg.ravel(),
        "K_printed_poles": Kpr.ravel(),
        "open_loop": sort_poles(np.linalg.eigvals(A)),
        "closed_loop": sort_poles(np.linalg.eigvals(A - B @ K)),
    }


def seed001():
    m = load_model("seed001")
    A, B = m.linearise()
    K = lqr(A, B, np.eye(4), 1.0)
    Kn = gain_to_native(K, m.native_order, m.angle_sign).ravel()
    eig = sort_poles(np.linalg.eigvals(A - B @ K))
    # eq. 50: G' = A_n - B_n K_n in the paper's order
    G = m.A_native - m.B_native @ Kn.reshape(1, 4)
    return {"model": m, "K": K.ravel(), "K_native": Kn, "closed_loop": eig, "G": G}


def seed002_reported_K_search():
    """Try the reported K in every state order and sign pattern on the Table I model.

    Returns the best (smallest) largest real part of eig(A - B K') over all
    24 permutations of K's entries times 16 sign patterns, and the pattern.
    """
    m = load_model("seed002")
    A, B = m.linearise()
    k = np.array(SEED002_PAPER_K)
    best = None
    for perm in itertools.permutations(range(4)):
        for signs in itertools.product((1, -1), repeat=4):
            Kp = (k[list(perm)] * np.array(signs)).reshape(1, 4)
            r = float(np.max(np.linalg.eigvals(A - B @ Kp).real))
            if best is None or r < best[0]:
                best = (r, perm, signs)
    return {"best_max_real": best[0], "perm": best[1], "signs": best[2], "tried": 24 * 16}


def seed002():
    m = load_model("seed002")
    A, B = m.linearise()
    ol = sort_poles(np.linalg.eigvals(A))
    K_place = place(A, B, SEED002_PAPER_DESIRED)
    cl_reported = sort_poles(np.linalg.eigvals(A - B @ np.array(SEED002_PAPER_K).reshape(1, 4)))
    return {
        "model": m,
        "A": A,
        "B": B,
        "open_loop": ol,
        "K_place": K_place.ravel(),
        "cl_with_place": sort_poles(np.linalg.eigvals(A - B @ K_place)),
        "cl_with_reported_K": cl_reported,
        "search": seed002_reported_K_search(),
        "effective_length": m.effective_length(),
    }


def _row(what, paper, ours):
    return {
        "what": what,
        "paper": paper,
        "ours": ours,
        "diff": (None if paper is None or ours is None else ours - paper),
    }


def table() -> list[dict]:
    rows = []
    s0 = seed000()
    for name, p, o in zip(("k_x", "k_xdot", "k_theta", "k_thetadot"), SEED000_PAPER_K, s0["K"]):
        rows.append({"seed": "000", **_row(f"K {name} (Ackermann, poles -1 ± j√3, -5, -5)", p, float(o))})
    for name, p, o in zip(("k_x", "k_xdot", "k_theta", "k_thetadot"), SEED000_PAPER_K, s0["K_printed_poles"]):
        rows.append({"seed": "000", **_row(f"K {name} (Ackermann, poles as printed -1 ± j1.732)", p, float(o))})
    s1 = seed001()
    for name, p, o in zip(("x", "phi", "xdot", "phidot"), SEED001_PAPER_K_NATIVE, s1["K_native"]):
        rows.append({"seed": "001", **_row(f"K {name} (LQR, own order)", p, float(o))})
    paper_eig = sort_poles(SEED001_PAPER_EIG)
    for i, (p, o) in enumerate(zip(paper_eig, s1["closed_loop"])):
        rows.append(
            {"seed": "001", "what": f"closed-loop eigenvalue {i + 1}", "paper": p, "ours": o, "diff": abs(o - p)}
        )
    s2 = seed002()
    for i, (p, o) in enumerate(zip(sort_poles(SEED002_PAPER_OPEN_LOOP), s2["open_loop"])):
        rows.append({"seed": "002", "what": f"open-loop pole {i + 1}", "paper": p, "ours": o, "diff": abs(o - p)})
    for name, p, o in zip(("k_x", "k_xdot", "k_theta", "k_thetadot"), SEED002_PAPER_K, s2["K_place"]):
        rows.append({"seed": "002", **_row(f"K {name} (place, paper's desired poles)", p, float(o))})
    for i, p in enumerate(sort_poles(SEED002_PAPER_DESIRED)):
        rows.append(
            {
                "seed": "002",
                "what": f"desired pole {i + 1}: eig(A - B K_place)",
                "paper": p,
                "ours": s2["cl_with_place"][i],
                "diff": abs(s2["cl_with_place"][i] - p),
            }
        )
    rows.append(
        {
            "seed": "002",
            "what": "max Re eig(A - B K_reported), best of 384 orders/signs",
            "paper": "< 0 (implied)",
            "ours": s2["search"]["best_max_real"],
            "diff": None,
        }
    )
    return rows


def _fmt(v):
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    v = complex(v)
    if abs(v.imag) < 1e-12:
        return f"{v.real:.5g}"
    return f"{v.real:.5g} {'+' if v.imag >= 0 else '−'} j{abs(v.imag):.5g}"


def markdown() -> str:
    lines = ["| seed | quantity | paper | ours | difference |", "| --- | --- | --- | --- | --- |"]
    for r in table():
        lines.append(f"| {r['seed']} | {r['what']} | {_fmt(r['paper'])} | {_fmt(r['ours'])} | {_fmt(r['diff'])} |")
    return "\n".join(lines)

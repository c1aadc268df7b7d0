"""Stability analysis of the open and closed loop (seed 000 section 3-4, seed 001 II-C/D).

Everything works on a :class:`System`: a state vector of n entries, an input
u, vectorised f(X, U), A(X, U) = df/dx and B(X, U) = df/du.  A system comes
from a Lagrangian derivation (host.model.lagrangian) or from a numeric linear model.

For a state feedback u = sat(u0 - K (x - x*)), |u| <= u_max:

* :func:`lyapunov_indirect`: eigenvalues of the linearised closed loop;
* :func:`krasovskii`: F(x) = A_cl(x)^T P + P A_cl(x) over a box around x*
  (P = I is Krasovskii's test as seed 000 states it: F = A + A^T negative
  definite; P from the Lyapunov equation of the linearisation is the
  generalised form, Slotine & Li thm. 3.8).  Sample-based: the largest scaled
  box in which no sample has F >= 0, or none, with the worst point;
* :func:`region_of_attraction`: the largest level set {V <= c} of the
  quadratic Lyapunov function V = z^T P z of the linearisation (A_cl^T P +
  P A_cl = -Q) on which sampled points have dV/dt < 0 for the nonlinear,
  saturated closed loop, then checked by simulating from its boundary;
* :func:`bass_gura_report`: controllability matrix, characteristic
  polynomial, W and T = ctrb W (seed 000 eqs. 20-25) and K = (alpha - a) T^-1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from host.model.dynamics import rk4_step
from host.model.plant import ctrb, rank_report


@dataclass
class System:
    name: str
    state_names: list
    f_batch: object          # (X (N,n), U (N,)) -> (N, n)
    A_batch: object          # -> (N, n, n)
    B_batch: object          # -> (N, n, 1)
    u_max: float = math.inf

    @property
    def n(self) -> int:
        return len(self.state_names)

    def f(self, x, u):
        return self.f_batch(np.atleast_2d(np.asarray(x, float)), np.array([float(u)]))[0]

    def linearise(self, x0, u0=0.0):
        X = np.atleast_2d(np.asarray(x0, float))
        U = np.array([float(u0)])
        return self.A_batch(X, U)[0], self.B_batch(X, U)[0].reshape(-1, 1)


def system_from_derivation(d, u_max=math.inf) -> System:
    n = d.n
    return System(name=d.spec.name, state_names=[str(s) for s in d.state],
                  f_batch=d.f_batch, A_batch=d.A_batch,
                  B_batch=lambda X, U: d.B_batch(X, U).reshape(-1, n, 1), u_max=u_max)


def system_from_linear(name, A, B, state_names, u_max=math.inf) -> System:
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1, 1)

    def f(X, U):
        return X @ A.T + np.outer(U, B[:, 0])

    return System(name=name, state_names=list(state_names), f_batch=f,
                  A_batch=lambda X, U: np.broadcast_to(A, (len(X),) + A.shape).copy(),
                  B_batch=lambda X, U: np.broadcast_to(B, (len(X),) + B.shape).copy(), u_max=u_max)


# ---- closed loop ----------------------------------------------------------------------
@dataclass
class ClosedLoop:
    system: System
    K: np.ndarray            # (n,)
    x_eq: np.ndarray         # operating point x*
    u_eq: float = 0.0
    u_max: float = math.inf

    def u(self, Z):
        """Saturated input for deviations Z (N, n)."""
        return np.clip(self.u_eq - Z @ self.K, -self.u_max, self.u_max)

    def g(self, Z):
        """dz/dt for deviations z = x - x*."""
        Z = np.atleast_2d(Z)
        return self.system.f_batch(Z + self.x_eq, self.u(Z))

    def jac(self, Z):
        """Closed-loop Jacobian at deviations Z: A + B dU/dz, dU/dz = -K unsaturated, 0 saturated."""
        Z = np.atleast_2d(Z)
        U = self.u(Z)
        A = self.system.A_batch(Z + self.x_eq, U)
        B = self.system.B_batch(Z + self.x_eq, U)[:, :, 0]
        lin = (np.abs(self.u_eq - Z @ self.K) < self.u_max).astype(float)
        return A - np.einsum("ni,j->nij", B * lin[:, None], self.K)

    def linear(self):
        A, B = self.system.linearise(self.x_eq, self.u_eq)
        return A - B @ self.K.reshape(1, -1)


def closed_loop(system: System, K, x_eq=None, u_eq=0.0, u_max=None) -> ClosedLoop:
    K = np.asarray(K, float).reshape(-1)
    if K.shape != (system.n,):
        raise ValueError(f"K needs {system.n} entries ({', '.join(system.state_names)}), got {K.size}")
    x_eq = np.zeros(system.n) if x_eq is None else np.asarray(x_eq, float)
    return ClosedLoop(system, K, x_eq, float(u_eq), system.u_max if u_max is None else float(u_max))


# ---- Lyapunov's indirect method ---------------------------------------------------------
def lyapunov_indirect(A_cl, tol=1e-9) -> dict:
    from host.model.lagrangian import classify
    out = classify(np.linalg.eigvals(A_cl), tol)
    out["method"] = "Lyapunov's indirect method (eigenvalues of the linearised closed loop)"
    return out


def lyapunov_matrix(A_cl, Q) -> np.ndarray:
    """P with A_cl^T P + P A_cl = -Q (needs A_cl Hurwitz)."""
    P = scipy.linalg.solve_continuous_lyapunov(np.asarray(A_cl, float).T, -np.asarray(Q, float))
    return (P + P.T) / 2


# ---- Krasovskii ----------------------------------------------------------------------------
def _box_samples(n, n_grid, n_random, rng):
    axes = [np.linspace(-1, 1, n_grid)] * n
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(n, -1).T
    rnd = rng.uniform(-1, 1, (n_random, n)) * rng.uniform(0, 1, (n_random, 1))
    # the box's faces and edges, where a failure first shows when the box grows
    face = rng.uniform(-1, 1, (n_random, n))
    idx = rng.integers(0, n, n_random)
    face[np.arange(n_random), idx] = np.sign(face[np.arange(n_random), idx]) + (face[np.arange(n_random), idx] == 0)
    face *= rng.uniform(0, 1, (n_random, 1))
    return np.vstack([grid, rnd, face])


def krasovskii(jac, box, P=None, n_grid=7, n_random=3000, seed=0, tol=1e-10) -> dict:
    """Krasovskii's test F(z) = A(z)^T P + P A(z) < 0 over the box |z_i| <= r box_i.

    ``jac``: Z (N, n) -> (N, n, n).  Returns the largest r in (0, 1] found
    (sample-based; r = 1: the whole box passes), or r = 0 when F is not
    negative definite at the origin, and the worst sample (largest eigenvalue
    of F) in the box examined.
    """
    box = np.asarray(box, float)
    n = box.size
    P = np.eye(n) if P is None else np.asarray(P, float)
    rng = np.random.default_rng(seed)
    U = _box_samples(n, n_grid, n_random, rng)
    Z = U * box

    def lam(Zs):
        A = jac(Zs)
        F = np.transpose(A, (0, 2, 1)) @ P + P @ A
        return np.linalg.eigvalsh(F)[:, -1]

    lam0 = float(lam(np.zeros((1, n)))[0])
    lams = lam(Z)
    rho = np.max(np.abs(U), axis=1)
    bad = lams >= -tol
    out = {"P": "identity (F = A + A^T)" if np.allclose(P, np.eye(n)) else "Lyapunov P",
           "box": box.tolist(), "samples": int(len(Z)), "max_eig_F_at_origin": lam0}
    if lam0 >= -tol:
        i = int(np.argmax(lams))
        out.update({"negative_definite_at_origin": False, "r": 0.0, "largest_box": None,
                    "worst_point": Z[i].tolist(), "worst_max_eig": float(lams[i])})
        return out
    r = 1.0
    if np.any(bad):
        # the failing samples closest to the origin, refined along their rays
        order = np.argsort(rho[bad])[:20]
        cand = U[bad][order]
        for u in cand:
            lo, hi = 0.0, 1.0
            for _ in range(30):
                mid = (lo + hi) / 2
                if lam((mid * u * box)[None, :])[0] >= -tol:
                    hi = mid
                else:
                    lo = mid
            r = min(r, hi * float(np.max(np.abs(u))))
        r *= 0.999
    inside = rho <= r
    i = int(np.argmax(np.where(inside, lams, -np.inf)))
    j = int(np.argmax(lams))
    out.update({"negative_definite_at_origin": True, "r": float(r),
                "largest_box": (r * box).tolist(), "whole_box": bool(not np.any(bad)),
                "worst_point_inside": Z[i].tolist(), "worst_max_eig_inside": float(lams[i]),
                "worst_point": Z[j].tolist(), "worst_max_eig": float(lams[j])})
    return out


# ---- region of attraction --------------------------------------------------------------------
def _rk4(g, Z, h):
    return rk4_step(g, Z, h)


def simulate(cl: ClosedLoop, Z0, t_end=10.0, h=0.005, ts=None):
    """Closed-loop trajectories from deviations Z0 (N, n); returns (Z(t_end), max V ratio fn input).

    ts: the controller sampled with zero-order hold at ts (u held between samples).
    Returns the array of states at every step (steps, N, n).
    """
    Z = np.array(Z0, float)
    steps = int(round(t_end / h))
    out = [Z.copy()]
    if ts is None:
        for _ in range(steps):
            Z = _rk4(cl.g, Z, h)
            out.append(Z.copy())
        return np.array(out)
    sub = max(1, int(round(ts / h)))
    hh = ts / sub
    for _ in range(int(round(t_end / ts))):
        U = cl.u(Z)

        def g(Zs, U=U):
            return cl.system.f_batch(Zs + cl.x_eq, U)

        for _ in range(sub):
            Z = _rk4(g, Z, hh)
        out.append(Z.copy())
    return np.array(out)


def region_of_attraction(cl: ClosedLoop, Q=None, n_dirs=2000, n_radii=80, seed=0, n_check=48,
                         t_end=15.0, ts=None, rho_max=None) -> dict:
    """Quadratic estimate {z^T P z <= c} checked on the nonlinear, saturated closed loop."""
    n = cl.system.n
    A_cl = cl.linear()
    ind = lyapunov_indirect(A_cl)
    if ind["verdict"] != "asymptotically stable":
        return {"available": False, "reason": f"the linearised closed loop is {ind['verdict']}: "
                "no quadratic Lyapunov function"}
    Q = np.eye(n) if Q is None else np.asarray(Q, float)
    P = lyapunov_matrix(A_cl, Q)
    Lc = np.linalg.cholesky(P)              # P = Lc Lc^T, V = |Lc^T z|^2
    Linv_T = np.linalg.inv(Lc.T)
    Pinv_diag = np.diag(np.linalg.inv(P))
    rng = np.random.default_rng(seed)
    D = rng.standard_normal((n_dirs, n))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    D = np.vstack([D, np.eye(n), -np.eye(n)])
    X_dir = D @ Linv_T.T                    # V(X_dir) = 1
    if rho_max is None:
        rho_max = 50.0 * max(1.0, float(np.max(np.abs(X_dir))))
    radii = np.geomspace(1e-4, 1.0, n_radii) * rho_max

    def vdot(rho, X):
        Z = rho[:, None] * X
        with np.errstate(all="ignore"):
            return 2 * np.einsum("ni,ij,nj->n", Z, P, cl.g(Z))

    # 1. coarse: the first radius on a geometric grid where dV/dt >= 0, per direction
    first_bad = np.full(len(D), np.inf)
    prev_ok = np.zeros(len(D))
    for rho in radii:
        open_ = np.isinf(first_bad)
        if not np.any(open_):
            break
        bad = ~(vdot(np.full(len(D), rho), X_dir) < 0)
        hit = bad & open_
        first_bad[hit] = rho
        prev_ok[open_ & ~bad] = rho
    limited = bool(np.all(np.isinf(first_bad)))
    if limited:
        rho_c = float(rho_max)
    else:
        # 2. bisection between the last good and the first bad radius, all directions at once
        sel = np.where(~np.isinf(first_bad))[0]
        lo, hi = prev_ok[sel].copy(), first_bad[sel].copy()
        for _ in range(40):
            mid = (lo + hi) / 2
            ok = vdot(mid, X_dir[sel]) < 0
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        rho_c = float(np.min(lo)) * 0.999
    # 3. verification on shells inside the estimate (a missed crossing shrinks it)
    for frac in np.linspace(0.02, 1.0, 50):
        bad = ~(vdot(np.full(len(D), frac * rho_c), X_dir) < 0)
        if np.any(bad):
            rho_c = 0.99 * frac * rho_c
            limited = False
            break
    if rho_c <= radii[0]:
        return {"available": True, "empty": True, "c": 0.0, "P": P.tolist(), "Q": Q.tolist(),
                "reason": "dV/dt >= 0 arbitrarily close to the operating point: the nonlinear loop is "
                          "not locally like its linearisation there (e.g. a discontinuous force such as "
                          "Coulomb friction, which the linearisation leaves out)"}
    c = rho_c ** 2
    extent = np.sqrt(c * Pinv_diag)
    solo = np.sqrt(c / np.diag(P))
    # saturation inside the estimate: max |K z| on {V <= c}
    Kv = cl.K.reshape(1, -1)
    u_peak = float(np.sqrt(c * (Kv @ np.linalg.inv(P) @ Kv.T)[0, 0]))
    # check: simulate from the boundary
    idx = rng.choice(len(D), size=min(n_check, len(D)), replace=False)
    Z0 = rho_c * X_dir[idx]

    def run(tsv):
        traj = simulate(cl, Z0, t_end=t_end, ts=tsv)
        V = np.einsum("tni,ij,tnj->tn", traj, P, traj)
        finite = np.all(np.isfinite(traj), axis=(0, 2))
        conv = finite & (V[-1] < 1e-3 * c)
        inv = finite & (np.max(V, axis=0) <= c * (1 + 1e-6))
        fails = [Z0[i].tolist() for i in np.where(~conv)[0][:3]]
        return {"converged": int(conv.sum()), "stayed_in_level_set": int(inv.sum()),
                "of": int(len(Z0)), "t_end": t_end, "failures": fails}

    check = {"continuous": run(None)}
    if ts:
        check[f"sampled_{ts:g}s"] = run(ts)
    return {"available": True, "empty": False, "Q": Q.tolist(), "P": P.tolist(), "c": float(c),
            "limited_by_search": limited, "rho_max": float(rho_max),
            "extent": extent.tolist(), "single_state_extent": solo.tolist(),
            "u_peak_in_estimate": u_peak, "u_max": cl.u_max,
            "saturates_inside": bool(u_peak > cl.u_max), "directions": int(len(D)),
            "check": check}


# ---- Bass-Gura (seed 000 eqs. 20-25) ---------------------------------------------------------
def bass_gura_W(a):
    """W of eq. 25 from a = (a1, ..., an): upper-left Hankel of (a_{n-1}, ..., a1, 1)."""
    n = len(a)
    coeffs = list(a[::-1][1:]) + [1.0]
    W = np.zeros((n, n))
    for i in range(n):
        for j in range(n - i):
            W[i, j] = coeffs[i + j]
    return W


def bass_gura_report(A, B, K=None, poles=None) -> dict:
    """Controllability matrix, rank, a, W, T = ctrb W; alpha and K = (alpha - a) T^-1."""
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1, 1)
    n = A.shape[0]
    Mc = ctrb(A, B)
    r = rank_report(Mc)
    a = np.real(np.poly(A))[1:]
    a = np.where(np.abs(a) < 1e-12 * max(1.0, float(np.max(np.abs(a)))), 0.0, a)  # rounding noise
    W = bass_gura_W(a)
    T = Mc @ W
    out = {"ctrb": Mc.tolist(), "rank": r["rank"], "n": n, "condition": r["condition"],
           "a": a.tolist(), "W": W.tolist(), "T": T.tolist()}
    if poles is None and K is not None:
        poles = np.linalg.eigvals(A - B @ np.asarray(K, float).reshape(1, -1))
    if poles is not None and r["rank"] == n:
        alpha = np.real(np.poly(poles))[1:]
        diff = (alpha - a)[::-1]
        Kbg = diff @ np.linalg.inv(T)
        out.update({"poles": [complex(p) for p in poles], "alpha": alpha.tolist(),
                    "alpha_minus_a": diff.tolist(), "K_bass_gura": Kbg.tolist()})
        if K is not None:
            Kr = np.asarray(K, float).reshape(-1)
            out["K_matches"] = bool(np.allclose(Kbg, Kr, rtol=1e-6, atol=1e-8 * max(1, np.abs(Kr).max())))
    return out

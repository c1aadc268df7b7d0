"""Stability analysis of the open and closed loop (seed 000 section 3-4, seed 001 II-C/D).

Everything works on a :class:`System`: a state vector of n entries, an input
u, vectorised f(X, U), A(X, U) = df/dx and B(X, U) = df/du.  A system comes
from a Lagrangian derivation (host.model.lagrangian) or from a numeric linear model.

For a state feedback u = sat(u0 - K (x - x*)), |u| <= u_max:

* :func:`lyapunov_indirect`: eigenvalues of the linearised closed loop;
* :func:`krasovskii`: F(x) = A_cl(x)^T P + P A_cl(x) over a box around x*
  (P = I is Krasovskii's test as seed 000 states it: F = A + A^T negative
  definite; P from the Lyapunov equation of the linearisation is the
  generalised form, Slotine & Li thm. 3.8).  Every failing sample ray is
  bisected to its first failure, the box is shrunk below the nearest one and
  then re-checked (corners, faces, interior, local maxima of the eigenvalue);
* :func:`region_of_attraction`: a level set {V <= c} of the quadratic
  Lyapunov function V = z^T P z of the linearisation (A_cl^T P + P A_cl = -Q):
  c just below the smallest V found (ray scan, then SLSQP from many starts)
  where dV/dt >= 0 for the nonlinear, saturated closed loop, then checked by
  dense sampling on and inside the set; trajectories from its boundary are
  simulated for information.

Both checks are sample-based: they make a missed failure unlikely, they do
not prove there is none.
* :func:`bass_gura_report`: controllability matrix, characteristic
  polynomial, W and T = ctrb W (seed 000 eqs. 20-25) and K = (alpha - a) T^-1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from host.model.dynamics import rk4_step
from host.model.plant import ctrb, rank_report


@dataclass
class System:
    name: str
    state_names: list
    f_batch: object  # (X (N,n), U (N,)) -> (N, n)
    A_batch: object  # -> (N, n, n)
    B_batch: object  # -> (N, n, 1)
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
    return System(
        name=d.spec.name,
        state_names=[str(s) for s in d.state],
        f_batch=d.f_batch,
        A_batch=d.A_batch,
        B_batch=lambda X, U: d.B_batch(X, U).reshape(-1, n, 1),
        u_max=u_max,
    )


def system_from_linear(name, A, B, state_names, u_max=math.inf) -> System:
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1, 1)

    def f(X, U):
        return X @ A.T + np.outer(U, B[:, 0])

    return System(
        name=name,
        state_names=list(state_names),
        f_batch=f,
        A_batch=lambda X, U: np.broadcast_to(A, (len(X),) + A.shape).copy(),
        B_batch=lambda X, U: np.broadcast_to(B, (len(X),) + B.shape).copy(),
        u_max=u_max,
    )


# ---- closed loop ----------------------------------------------------------------------
@dataclass
class ClosedLoop:
    system: System
    K: np.ndarray  # (n,)
    x_eq: np.ndarray  # operating point x*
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


def _lam_max_fn(jac, P):
    """Z (N, n) -> largest eigenvalue of F(z) = A(z)^T P + P A(z); +inf where A is not finite."""

    def lam(Z):
        Z = np.atleast_2d(np.asarray(Z, float))
        out = np.empty(len(Z))
        for i in range(0, len(Z), 20000):
            with np.errstate(all="ignore"):
                A = np.asarray(jac(Z[i : i + 20000]), float)
                F = np.transpose(A, (0, 2, 1)) @ P + P @ A
            ok = np.all(np.isfinite(F), axis=(1, 2))
            F[~ok] = 0.0
            lm = np.linalg.eigvalsh(F)[:, -1]
            lm[~ok] = np.inf
            out[i : i + 20000] = lm
        return out

    return lam


def first_failure(fails, U, t_grid, n_bisect=40):
    """First scale t along each ray t U_i at which ``fails`` holds.

    ``fails``: W (N, n) -> bool (N,).  The rays are scanned on ``t_grid``
    (increasing), and the first failing grid interval of every ray is bisected.
    Returns t (N,): a failing scale (``fails(t U_i)`` is true), +inf where
    the ray passes at every grid point.  A failure that starts and ends between
    two grid points is not seen: callers check the result densely.
    """
    U = np.atleast_2d(np.asarray(U, float))
    N = len(U)
    hi = np.full(N, np.inf)
    lo = np.zeros(N)
    open_ = np.ones(N, bool)
    for t in t_grid:
        idx = np.flatnonzero(open_)
        if idx.size == 0:
            break
        f = fails(t * U[idx])
        hi[idx[f]] = t
        lo[idx[~f]] = t
        open_[idx[f]] = False
    sel = np.flatnonzero(np.isfinite(hi))
    a, b = lo[sel], hi[sel]
    for _ in range(n_bisect):
        if sel.size == 0:
            break
        mid = (a + b) / 2
        f = fails(mid[:, None] * U[sel])
        b = np.where(f, mid, b)
        a = np.where(f, a, mid)
    hi[sel] = b
    return hi


def _box_check_points(n, n_grid, n_face, n_inner, rng):
    """Points of the unit box [-1, 1]^n: every corner, a grid and random points on every face, interior."""
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * n, indexing="ij")).reshape(n, -1).T
    g = np.linspace(-1, 1, n_grid)
    grid = np.array(np.meshgrid(*[g] * (n - 1), indexing="ij")).reshape(n - 1, -1).T if n > 1 else np.zeros((1, 0))
    faces = []
    per = max(1, n_face // (2 * n))
    for i in range(n):
        for s in (-1.0, 1.0):
            pts = np.vstack([grid, rng.uniform(-1, 1, (per, n - 1))])
            faces.append(np.insert(pts, i, s, axis=1))
    inner = rng.uniform(-1, 1, (n_inner, n))
    return corners, np.vstack(faces), inner


def krasovskii(
    jac,
    box,
    P=None,
    n_grid=7,
    n_random=3000,
    seed=0,
    tol=1e-10,
    margin=1e-3,
    n_face=8000,
    n_inner=4000,
    n_local=8,
    max_rounds=8,
) -> dict:
    """Krasovskii's test F(z) = A(z)^T P + P A(z) < 0 over the box |z_i| <= r box_i.

    Parameters
    ----------
    jac : callable
        Z (N, n) -> (N, n, n), the closed-loop Jacobian at deviations Z.
    box : array_like
        Half-widths of the largest box examined.
    P : array_like, optional
        Default identity (F = A + A^T, Krasovskii's form); a Lyapunov P gives the generalised test.
    margin : float
        The box reported is (1 - margin) times the smallest failing scale found.

    Returns
    -------
    dict
        ``r`` in [0, 1] and ``largest_box`` = r box; r = 0 with ``largest_box`` None when F is
        not negative definite at the origin (or no box passes the check).  Method: every
        failing sample of the box (a grid, random points, face points) is a ray from the origin
        scanned and bisected to its first failure; r is the smallest such scale times
        (1 - margin).  The box r box is then re-checked -- all corners, a grid and random
        points on every face, random interior points and local maximisations of the largest
        eigenvalue of F (L-BFGS-B within the box) -- and any failure there is bisected too and
        r shrunk, until the check passes.  Sample-based: not a proof.
    """
    from scipy.optimize import minimize

    box = np.asarray(box, float)
    n = box.size
    P = np.eye(n) if P is None else np.asarray(P, float)
    rng = np.random.default_rng(seed)
    lam = _lam_max_fn(jac, P)

    def fails_unit(W):  # W in box units
        return ~(lam(W * box) < -tol)

    U = _box_samples(n, n_grid, n_random, rng)
    Z = U * box
    lam0 = float(lam(np.zeros((1, n)))[0])
    lams = lam(Z)
    bad = ~(lams < -tol)
    out = {
        "P": "identity (F = A + A^T)" if np.allclose(P, np.eye(n)) else "Lyapunov P",
        "box": box.tolist(),
        "samples": int(len(Z)),
        "max_eig_F_at_origin": lam0,
        "margin": margin,
    }
    j = int(np.argmax(lams))
    out.update({"worst_point": Z[j].tolist(), "worst_max_eig": float(lams[j])})
    if lam0 >= -tol:
        out.update(
            {
                "negative_definite_at_origin": False,
                "r": 0.0,
                "largest_box": None,
                "whole_box": False,
                "method": "F at the operating point",
            }
        )
        return out
    t_grid = np.geomspace(1e-3, 1.0, 40)
    nearest = {"scale": math.inf, "point": None, "max_eig": None}

    def bisect_rays(W):
        t = first_failure(fails_unit, W, t_grid)
        s = t * np.max(np.abs(W), axis=1)
        i = int(np.argmin(s))
        if np.isfinite(s[i]) and s[i] < nearest["scale"]:
            p = t[i] * W[i] * box
            nearest.update({"scale": float(s[i]), "point": p.tolist(), "max_eig": float(lam(p[None])[0])})
        return float(s[i])

    n_rays = int(bad.sum())
    r = 1.0
    if n_rays:
        r = min(1.0, (1 - margin) * bisect_rays(U[bad]))
    corners, faces, inner = _box_check_points(n, 5, n_face, n_inner, rng)
    C = np.vstack([corners, faces, inner])
    lo_b, hi_b = -box, box
    rounds = 0
    while True:
        Zc = r * C * box
        lc = lam(Zc)
        # local maxima of the largest eigenvalue within the box, from the worst samples
        loc = []
        for i in np.argsort(lc)[::-1][:n_local]:
            res = minimize(
                lambda z: -float(lam(z[None])[0]),
                Zc[i],
                method="L-BFGS-B",
                bounds=list(zip(r * lo_b, r * hi_b)),
                options={"maxiter": 60},
            )
            loc.append(np.clip(res.x, r * lo_b, r * hi_b))
        Zl = np.array(loc).reshape(-1, n)
        Zall = np.vstack([Zc, Zl])
        lall = np.concatenate([lc, lam(Zl)])
        badc = ~(lall < -tol)
        if not np.any(badc):
            break
        rounds += 1
        n_rays += int(badc.sum())
        s = bisect_rays(Zall[badc] / box)
        r = min(r * (1 - margin), (1 - margin) * s)
        if rounds >= max_rounds or r < 1e-9:
            r = 0.0
            break
    if r == 0.0:
        out.update(
            {
                "negative_definite_at_origin": True,
                "r": 0.0,
                "largest_box": None,
                "whole_box": False,
                "method": f"no box passed the check after {rounds} rounds",
            }
        )
        return out
    i = int(np.argmax(lall))
    out.update(
        {
            "negative_definite_at_origin": True,
            "r": float(r),
            "largest_box": (r * box).tolist(),
            "whole_box": bool(n_rays == 0),
            "worst_point_inside": Zall[i].tolist(),
            "worst_max_eig_inside": float(lall[i]),
            "nearest_failure": nearest if nearest["point"] is not None else None,
            "failing_rays_bisected": n_rays,
            "recheck_rounds": rounds,
            "check": {
                "corners": int(len(corners)),
                "face_points": int(len(faces)),
                "interior_points": int(len(inner)),
                "local_maximisations": int(len(Zl)),
                "max_eig_F": float(lall[i]),
            },
            "method": (
                f"every failing sample ray bisected ({n_rays} rays), r = (1 - {margin:g}) x the smallest "
                f"failing scale; the box r*box re-checked at its {len(corners)} corners, {len(faces)} face "
                f"points, {len(inner)} interior points and {len(Zl)} local maxima of max eig F"
            ),
        }
    )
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


def region_of_attraction(
    cl: ClosedLoop,
    Q=None,
    n_dirs=20000,
    n_radii=80,
    seed=0,
    n_check=48,
    t_end=15.0,
    ts=None,
    rho_max=None,
    n_starts=24,
    margin=2e-3,
    n_verify=100000,
    max_rounds=6,
) -> dict:
    """Quadratic estimate {z^T P z <= c} of the region of attraction, checked densely.

    V = z^T P z with A_cl^T P + P A_cl = -Q (the linearisation).  The level c is (1 - margin)
    times the smallest V found at a point with dV/dt >= 0 for the nonlinear, saturated loop:

    1. a ray scan of ``n_dirs`` directions (geometric radius grid, then bisection) for the first
       radius with dV/dt >= 0;
    2. SLSQP from ``n_starts`` of those crossings (the lowest, and some random ones): minimise V
       subject to (dV/dt) / V >= 0; every result is turned into a witness, a point on its ray
       where dV/dt >= 0 holds;
    3. a dense check inside the set: dV/dt < 0 at ``n_verify`` random points on the level set
       {V = c} and inside it, and on 20 shells of every scan direction.  A failing sample is a
       new witness; c is lowered and the check repeated.

    Returns a dict with ``c``, the witness (``c_min_found``, ``witness_point``), the method, the
    margin and the check; ``empty`` when dV/dt >= 0 arbitrarily close to the operating point.
    Sample-based: the check makes a missed crossing unlikely, it does not prove there is none.
    """
    from scipy.optimize import minimize

    n = cl.system.n
    A_cl = cl.linear()
    ind = lyapunov_indirect(A_cl)
    if ind["verdict"] != "asymptotically stable":
        return {
            "available": False,
            "reason": f"the linearised closed loop is {ind['verdict']}: no quadratic Lyapunov function",
        }
    Q = np.eye(n) if Q is None else np.asarray(Q, float)
    P = lyapunov_matrix(A_cl, Q)
    Lc = np.linalg.cholesky(P)  # P = Lc Lc^T, V = |Lc^T z|^2
    Linv_T = np.linalg.inv(Lc.T)  # z = Linv_T w, V = |w|^2
    Pinv_diag = np.diag(np.linalg.inv(P))
    rng = np.random.default_rng(seed)
    D = rng.standard_normal((n_dirs, n))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    D = np.vstack([D, np.eye(n), -np.eye(n)])
    if rho_max is None:
        rho_max = 50.0 * max(1.0, float(np.max(np.abs(D @ Linv_T.T))))

    def vdot(W):
        Z = np.atleast_2d(W) @ Linv_T.T
        with np.errstate(all="ignore"):
            return 2 * np.einsum("ni,ij,nj->n", Z, P, cl.g(Z))

    def fails(W):
        return ~(vdot(W) < 0)

    def ray_witness(s, hi):
        """First failing radius along the unit direction s, scanned up to hi (inf if none)."""
        grid = np.linspace(hi / 400, hi, 400)
        f = fails(grid[:, None] * s)
        if not f.any():
            return math.inf
        k = int(np.argmax(f))
        a, b = (grid[k - 1] if k else 0.0), grid[k]
        for _ in range(50):
            mid = (a + b) / 2
            a, b = (a, mid) if fails(mid * s[None, :])[0] else (mid, b)
        return float(b)

    # 1. ray scan
    radii = np.geomspace(1e-4, 1.0, n_radii) * rho_max
    rho = first_failure(fails, D, radii)
    finite = np.isfinite(rho)
    base = {
        "available": True,
        "Q": Q.tolist(),
        "P": P.tolist(),
        "margin": margin,
        "directions": int(len(D)),
        "u_max": cl.u_max,
    }
    if finite.any() and float(np.min(rho)) <= radii[0]:
        i = int(np.argmin(rho))
        return {
            **base,
            "empty": True,
            "c": 0.0,
            "witness_point": (rho[i] * D[i] @ Linv_T.T).tolist(),
            "c_min_found": float(rho[i] ** 2),
            "method": "ray scan: dV/dt >= 0 at the smallest radius scanned",
            "reason": "dV/dt >= 0 arbitrarily close to the operating point: the nonlinear loop is "
            "not locally like its linearisation there (e.g. a discontinuous force such as "
            "Coulomb friction, which the linearisation leaves out)",
        }
    best: dict[str, Any] = {"c": math.inf, "w": None}  # the smallest V found with dV/dt >= 0, and where

    def consider(w_dir, r):
        if np.isfinite(r) and r**2 < best["c"]:
            best.update({"c": float(r**2), "w": r * w_dir})

    if finite.any():
        i = int(np.argmin(np.where(finite, rho, np.inf)))
        consider(D[i], rho[i])

    # 2. constrained minimisation: min |w|^2 s.t. (dV/dt)/V >= 0, from many starts
    def h(w):
        ww = float(w @ w)
        return float(vdot(w[None])[0] / ww) if ww > 0 else -1.0

    def h_jac(w):
        dlt = 1e-7 * max(1e-3, float(np.linalg.norm(w)))
        E = np.eye(n) * dlt
        Wp = np.vstack([w + E, w - E])
        hv = vdot(Wp) / np.einsum("ni,ni->n", Wp, Wp)
        return (hv[:n] - hv[n:]) / (2 * dlt)

    n_opt = 0

    def optimise(w0):
        nonlocal n_opt
        n_opt += 1
        try:
            res = minimize(
                lambda w: (float(w @ w), 2 * w),
                w0,
                jac=True,
                method="SLSQP",
                constraints=[{"type": "ineq", "fun": h, "jac": h_jac}],
                options={"maxiter": 200, "ftol": 1e-14},
            )
            w = res.x
        except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - non-finite dynamics
            return
        nw = float(np.linalg.norm(w))
        if not (np.isfinite(nw) and nw > 0):
            return
        s = w / nw
        consider(s, ray_witness(s, 1.05 * nw))

    if finite.any():
        order = np.flatnonzero(finite)[np.argsort(rho[finite])]
        k_low = max(1, (2 * n_starts) // 3)
        starts = list(order[:k_low])
        rest = order[k_low:]
        if rest.size:
            starts += list(rng.choice(rest, size=min(n_starts - k_low, rest.size), replace=False))
        for i in starts:
            optimise(rho[i] * D[i])
        if best["w"] is not None:
            optimise(best["w"])  # polish the best
    limited = best["w"] is None
    c = rho_max**2 if limited else (1 - margin) * best["c"]

    # 3. dense check on and inside {V <= c}
    fracs = np.linspace(0.05, 1.0, 20)
    rounds = 0
    while True:
        Dv = rng.standard_normal((n_verify, n))
        Dv /= np.linalg.norm(Dv, axis=1, keepdims=True)
        k_on = n_verify // 4
        rv = np.concatenate([np.ones(k_on), rng.uniform(0, 1, n_verify - k_on) ** (1 / n)])
        Wv = np.vstack([math.sqrt(c) * rv[:, None] * Dv] + [f * math.sqrt(c) * D for f in fracs])
        vd = vdot(Wv)
        badv = ~(vd < 0)
        if not np.any(badv):
            break
        rounds += 1
        Wb = Wv[badv]
        nb = np.linalg.norm(Wb, axis=1)
        for j in np.argsort(nb)[:5]:
            s = Wb[j] / nb[j]
            consider(s, ray_witness(s, nb[j]))
            optimise(Wb[j])
        limited = False
        c = (1 - margin) * best["c"]
        if rounds >= max_rounds:
            break
    V_all = np.einsum("ni,ni->n", Wv, Wv)
    worst = float(np.max(vd / np.maximum(V_all, 1e-300)))
    c = float(c)
    extent = np.sqrt(c * Pinv_diag)
    solo = np.sqrt(c / np.diag(P))
    Kv = cl.K.reshape(1, -1)
    u_peak = float(np.sqrt(c * (Kv @ np.linalg.inv(P) @ Kv.T)[0, 0]))
    witness = None if best["w"] is None else best["w"] @ Linv_T.T
    out = {
        **base,
        "empty": False,
        "c": c,
        "limited_by_search": bool(limited),
        "rho_max": float(rho_max),
        "c_min_found": None if limited else best["c"],
        "witness_point": None if witness is None else witness.tolist(),
        "witness_vdot": None if witness is None else float(vdot(best["w"][None])[0]),
        "method": (
            f"min V subject to dV/dt >= 0: ray scan of {len(D)} directions, SLSQP from {n_opt} "
            f"starts; c = (1 - {margin:g}) x the smallest V found with dV/dt >= 0"
            if not limited
            else f"no dV/dt >= 0 found up to V = {rho_max**2:.4g} (search limit)"
        ),
        "verification": {
            "samples": int(len(Wv)),
            "on_level_set": int(k_on),
            "inside": int(len(Wv) - k_on),
            "passed": bool(not np.any(badv)),
            "rounds_that_lowered_c": rounds,
            "max_vdot_over_V": worst,
        },
        "extent": extent.tolist(),
        "single_state_extent": solo.tolist(),
        "u_peak_in_estimate": u_peak,
        "saturates_inside": bool(u_peak > cl.u_max),
    }
    if np.any(badv):
        out.update({"empty": True, "c": 0.0, "reason": f"the dense check still failed after {rounds} rounds"})
        return out
    # simulation from the boundary (informative: trajectories are not part of the verdict)
    if not n_check:
        out["check"] = {}
        return out
    idx = rng.choice(len(D), size=min(n_check, len(D)), replace=False)
    Z0 = math.sqrt(c) * D[idx] @ Linv_T.T

    def run(tsv):
        traj = simulate(cl, Z0, t_end=t_end, ts=tsv, h=0.01)
        V = np.einsum("tni,ij,tnj->tn", traj, P, traj)
        fin = np.all(np.isfinite(traj), axis=(0, 2))
        conv = fin & (V[-1] < 1e-3 * c)
        inv = fin & (np.max(V, axis=0) <= c * (1 + 1e-6))
        fails_ = [Z0[i].tolist() for i in np.where(~conv)[0][:3]]
        return {
            "converged": int(conv.sum()),
            "stayed_in_level_set": int(inv.sum()),
            "of": int(len(Z0)),
            "t_end": t_end,
            "failures": fails_,
        }

    out["check"] = {"continuous": run(None)}
    if ts:
        out["check"][f"sampled_{ts:g}s"] = run(ts)
    return out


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
    out = {
        "ctrb": Mc.tolist(),
        "rank": r["rank"],
        "n": n,
        "condition": r["condition"],
        "a": a.tolist(),
        "W": W.tolist(),
        "T": T.tolist(),
    }
    if poles is None and K is not None:
        poles = np.linalg.eigvals(A - B @ np.asarray(K, float).reshape(1, -1))
    if poles is not None and r["rank"] == n:
        alpha = np.real(np.poly(poles))[1:]
        diff = (alpha - a)[::-1]
        Kbg = diff @ np.linalg.inv(T)
        out.update(
            {
                "poles": [complex(p) for p in poles],
                "alpha": alpha.tolist(),
                "alpha_minus_a": diff.tolist(),
                "K_bass_gura": Kbg.tolist(),
            }
        )
        if K is not None:
            Kr = np.asarray(K, float).reshape(-1)
            out["K_matches"] = bool(np.allclose(Kbg, Kr, rtol=1e-6, atol=1e-8 * max(1, np.abs(Kr).max())))
    return out

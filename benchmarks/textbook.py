"""The benchmark problem written the way a user would from CasADi's direct-collocation
example (``direct_collocation_opti.py``): the reference the product is compared against.

Opti stack, MX symbols, explicit dynamics with the drag matrix inverted symbolically,

    Ż = R_θ · inv(M(α)) · Y(α, H)      (inv of an MX: a linear-solve node),

built from the model's own ``M`` and ``Y`` Functions (no second derivation of the
swimmer), Radau collocation of degree 3 from ``casadi.collocation_points`` /
``casadi.collocation_coeff``, one collocation polynomial and one constant field per
control interval, every constraint handed to Opti as ``subject_to``. Everything is
nondimensional (ℓ, τ, H₀, D₀). The field is not rescaled (a textbook script would not).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from benchmarks.problem import BenchmarkProblem
from models.simulate import simulate_nd
from models.swimmer import SwimmerModel, build_model

ACCEPTED_STATUSES: tuple[str, ...] = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""Ipopt statuses counted as success."""
RESIM_RTOL: float = 1e-10
"""CVODES relative tolerance of the re-simulation."""
RESIM_ATOL: float = 1e-12
"""CVODES absolute tolerance of the re-simulation (ℓ, rad)."""
SAME_TIME_RTOL: float = 1e-12
"""Two output times closer than this fraction of the horizon are one (Radau's last point
is the interval's end)."""
INTERVAL_ROUNDING: float = 1e-9
"""Added to t/h before flooring, so that a boundary time lands in the interval it starts."""


def explicit_rhs(model: SwimmerModel) -> ca.Function:
    """(Z, H) → Ż = R_θ inv(M(α)) Y(α, H) as an MX Function of the model's M and Y."""
    Z = ca.MX.sym("Z", model.nx)
    H = ca.MX.sym("H", 2)
    alpha = Z[3:]
    V = ca.mtimes(ca.inv(model.M(alpha)), model.Y(alpha, H))  # body-frame velocity
    c, s = ca.cos(Z[2]), ca.sin(Z[2])
    R = ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))
    return ca.Function("f", [Z, H], [ca.vertcat(ca.mtimes(R, V[0:2]), V[2:])], ["Z", "H"], ["Zdot"])


@dataclass
class TextbookOCP:
    """A built textbook NLP (Opti) of one N.

    Attributes:
        opti: the Opti instance (solver set).
        N: control intervals.
        X: list of N + 1 state variables at the interval boundaries (nx each).
        XC: list of N collocation-state variables (nx × d each).
        U: list of N field variables (2 each, units H₀, body frame).
        J: the objective expression.
        t_colloc: (N, d) collocation times (τ).
        build_time_s: wall time to build the Opti problem (Python side).
    """

    opti: ca.Opti
    N: int
    X: list[ca.MX]
    XC: list[ca.MX]
    U: list[ca.MX]
    J: ca.MX
    t_colloc: np.ndarray
    build_time_s: float


@dataclass
class TextbookResult:
    """A textbook solve.

    Attributes:
        N: control intervals.
        status, success: Ipopt's return status and whether it is accepted.
        iterations: Ipopt iterations.
        objective: J (nondimensional, as defined by the benchmark).
        build_time_s: Opti building plus the nlpsol construction inside the first solve.
        solve_time_s: Ipopt's own wall time (t_wall_total).
        solve_cpu_s: Ipopt's own process time (t_proc_total).
        t_wall_nlp: the per-callback wall times from the solver stats (s).
        t_wall_nlp_fg: their sum (s).
        n_call: the per-callback call counts.
        H: (N, 2) optimal fields (H₀, body frame).
        Z: (N + 1, nx) states at the interval boundaries.
        Zc: (N, d, nx) states at the collocation points.
        resim_error_ell: max |p_resim − p_colloc| over boundaries and collocation points (ℓ).
        resim_status: the integrator's status.
        max_iter_reached: True when Ipopt stopped at max_iter.
        n_variables, n_constraints: the NLP's size as Opti states it.
    """

    N: int
    status: str
    success: bool
    iterations: int
    objective: float
    build_time_s: float
    solve_time_s: float
    solve_cpu_s: float
    t_wall_nlp: dict[str, float]
    t_wall_nlp_fg: float
    n_call: dict[str, int]
    H: np.ndarray
    Z: np.ndarray
    Zc: np.ndarray
    resim_error_ell: float
    resim_status: str
    max_iter_reached: bool
    n_variables: int
    n_constraints: int


Initial = tuple[np.ndarray, np.ndarray, np.ndarray]
"""An initial guess (Z (N+1, nx), Zc (N, d, nx), H (N, 2)), nondimensional."""


def build(
    bench: BenchmarkProblem,
    N: int,
    ipopt_options: dict[str, Any],
    model: SwimmerModel | None = None,
    initial: Initial | None = None,
) -> TextbookOCP:
    """The Opti problem of ``bench`` on N control intervals, as in CasADi's example.

    ``initial`` is None for the benchmark's rest guess (every state Z0, H = 0), else the
    guess (Z at the interval boundaries, Zc at the collocation points, H per interval).
    """
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N must be a positive integer, got {N!r}")
    t0 = time.perf_counter()
    model = build_model(bench.params) if model is None else model
    nx, d = model.nx, bench.degree
    f = explicit_rhs(model)
    tau = ca.collocation_points(d, bench.scheme)
    C, Dc, B = ca.collocation_coeff(tau)
    T = bench.period_tau
    h = T / N
    lim = math.pi - bench.alpha_margin_rad
    t_colloc = (np.arange(N)[:, None] + np.asarray(tau, dtype=float)[None, :]) * h

    if initial is None:
        z0 = bench.Z0_nd
        initial = (np.tile(z0, (N + 1, 1)), np.tile(z0, (N, d, 1)), np.zeros((N, 2)))
    Zg, Zcg, Hg = (np.asarray(a, dtype=float) for a in initial)
    if Zg.shape != (N + 1, nx) or Zcg.shape != (N, d, nx) or Hg.shape != (N, 2):
        raise ValueError(
            f"initial must have shapes ({N + 1}, {nx}), ({N}, {d}, {nx}), ({N}, 2); "
            f"got {Zg.shape}, {Zcg.shape}, {Hg.shape}"
        )

    opti = ca.Opti()
    J = 0
    Xk = opti.variable(nx)
    opti.subject_to(Xk == ca.DM(bench.Z0_nd))
    opti.set_initial(Xk, Zg[0])
    X, XC, U = [Xk], [], []
    for k in range(N):
        Uk = opti.variable(2)
        opti.set_initial(Uk, Hg[k])
        Xc = opti.variable(nx, d)
        opti.set_initial(Xc, Zcg[k].T)
        Zk = ca.horzcat(Xk, Xc)
        Pidot = ca.mtimes(Zk, C) / h
        opti.subject_to(Pidot == f(Xc, Uk))  # f maps over the d columns
        # path constraints at every collocation point
        opti.subject_to(opti.bounded(-lim, ca.vec(Xc[3:, :]), lim))
        opti.subject_to(model.D(Xc[3:, :]).T >= bench.delta_D0)
        # quadrature of |H|² + w|p − p_ref|² at the collocation points
        pref = ca.DM(bench.p_ref_nd(t_colloc[k]).T)  # 2 × d
        err2 = ca.sum1((Xc[0:2, :] - pref) ** 2)
        Jk = ca.sumsqr(Uk) + bench.weight * err2
        J = J + ca.mtimes(Jk, B) * h
        Xk_end = ca.mtimes(Zk, Dc)
        Xk = opti.variable(nx)
        opti.set_initial(Xk, Zg[k + 1])
        opti.subject_to(Xk_end == Xk)
        X.append(Xk)
        XC.append(Xc)
        U.append(Uk)
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False, "record_time": True}, dict(ipopt_options))
    return TextbookOCP(opti, N, X, XC, U, J, t_colloc, time.perf_counter() - t0)


def resimulate(model: SwimmerModel, bench: BenchmarkProblem, ocp: TextbookOCP, Z: np.ndarray, Zc: np.ndarray, H: np.ndarray) -> tuple[float, str]:
    """Re-simulate the pwc fields with CVODES; max |p_resim − p_colloc| (ℓ) over the
    interval boundaries and the collocation points, and the integrator status."""
    N = ocp.N
    h = bench.period_tau / N
    t_b = np.arange(N + 1) * h
    t_all = np.concatenate([t_b, ocp.t_colloc.ravel()])
    Z_all = np.concatenate([Z, Zc.reshape(-1, Z.shape[1])])
    order = np.argsort(t_all, kind="stable")
    t_all, Z_all = t_all[order], Z_all[order]
    keep = np.concatenate([[True], np.diff(t_all) > SAME_TIME_RTOL * bench.period_tau])
    t_all, Z_all = t_all[keep], Z_all[keep]
    k = np.clip(np.floor(t_all[:-1] / h + INTERVAL_ROUNDING).astype(int), 0, N - 1)
    res = simulate_nd(model, Z[0], t_all, H[k], frame="body", kind="pwc", rtol=RESIM_RTOL, atol=RESIM_ATOL)
    if not res.success:
        return math.inf, res.status
    return float(np.max(np.linalg.norm(res.Z[:, :2] - Z_all[:, :2], axis=1))), res.status


def solve(
    bench: BenchmarkProblem,
    N: int,
    ipopt_options: dict[str, Any],
    model: SwimmerModel | None = None,
    initial: Initial | None = None,
) -> TextbookResult:
    """Build and solve the textbook NLP (from rest unless ``initial``); re-simulate its fields."""
    model = build_model(bench.params) if model is None else model
    ocp = build(bench, N, ipopt_options, model, initial)
    opti = ocp.opti
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        values = sol.value
        st = sol.stats()
    except RuntimeError:  # Opti raises when Ipopt does not succeed; take the last iterate
        values = opti.debug.value
        st = opti.stats()
    wall = time.perf_counter() - t0
    status = str(st.get("return_status", "unknown"))
    t_total = float(st.get("t_wall_total", wall))
    fg_keys = [k for k in st if k.startswith("t_wall_nlp_")]
    H = np.array([np.asarray(values(u), dtype=float).ravel() for u in ocp.U])
    Z = np.array([np.asarray(values(x), dtype=float).ravel() for x in ocp.X])
    Zc = np.array([np.asarray(values(xc), dtype=float).T for xc in ocp.XC])  # (N, d, nx)
    err, rstatus = resimulate(model, bench, ocp, Z, Zc, H)
    return TextbookResult(
        N=N,
        status=status,
        success=status in ACCEPTED_STATUSES,
        iterations=int(st.get("iter_count", -1)),
        objective=float(values(ocp.J)),
        build_time_s=ocp.build_time_s + max(0.0, wall - t_total),
        solve_time_s=t_total,
        solve_cpu_s=float(st.get("t_proc_total", math.nan)),
        t_wall_nlp={k: float(st[k]) for k in fg_keys},
        t_wall_nlp_fg=float(sum(st[k] for k in fg_keys)),
        n_call={k: int(st[k]) for k in st if k.startswith("n_call_nlp_")},
        H=H,
        Z=Z,
        Zc=Zc,
        resim_error_ell=err,
        resim_status=rstatus,
        max_iter_reached=status == "Maximum_Iterations_Exceeded",
        n_variables=int(opti.nx),
        n_constraints=int(opti.ng),
    )

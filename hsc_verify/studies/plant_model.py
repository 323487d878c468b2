"""The cross-check's plant-model numerics (model.md): linearisations, ZOH runs, DC
equilibria, the nonlinear-vs-linear amplitude study (their checks, tables and figures:
:mod:`hsc_verify.reports.crosscheck.model`)."""

from __future__ import annotations

import control
import numpy as np
from scipy.integrate import solve_ivp

from ..params import Impedances, PlantParams
from ..plant import nonlinear as nl
from ..plant.discrete import zoh
from ..plant.linear import IY, NU, OUTPUTS, LinearPlant, linear_plant

__all__ = ["LINEARIZE_EPS", "amplitude_study", "crossing", "dc_column", "fit_order",
           "linear_run", "linearisation_differences", "nonlinear_outputs", "state_rel",
           "zoh_reference", "zoh_run"]

#: Forward-difference step of control.linearize (its default 1e-6 leaves a
#: truncation error ~1e-7 from the Fiala tyre's |alpha| alpha term).
LINEARIZE_EPS = 1e-8


def _rowrel(ref: np.ndarray, other: np.ndarray) -> float:
    """Max over rows of max|ref - other| / max|ref row| (all-zero rows: scaled by max|ref|)."""
    ref, other = np.asarray(ref, float), np.asarray(other, float)
    full = max(float(np.max(np.abs(ref))), 1e-300)
    out = 0.0
    for i in range(ref.shape[0]):
        s = float(np.max(np.abs(ref[i])))
        out = max(out, float(np.max(np.abs(ref[i] - other[i]))) / (s if s > 0 else full))
    return out


def linearisation_differences(p: PlantParams, z: Impedances) -> dict[str, float]:
    """Row-scaled relative differences of (A, B, C) between the three linearisations."""
    lp = linear_plant(p, z)
    x0, u0 = np.zeros(9), np.zeros(NU)
    lin = control.linearize(nl.nonlinear_iosys(p, z), x0, u0, copy_names=True,
                            eps=LINEARIZE_EPS)
    A9, B9 = nl.casadi_jacobian(p, z, x0, u0)
    C9, _ = nl.casadi_output_jacobian(p, z, x0, u0)
    hand = (lp.A, lp.B, lp.C)
    cas = (A9[:8, :8], B9[:8], C9[:, :8])
    ctl = (np.asarray(lin.A)[:8, :8], np.asarray(lin.B)[:8], np.asarray(lin.C)[:, :8])

    def worst(m1: tuple[np.ndarray, ...], m2: tuple[np.ndarray, ...]) -> float:
        return max(_rowrel(a, b) for a, b in zip(m1, m2, strict=True))

    xs = [A9[8], A9[:, 8], B9[8], C9[:, 8], np.asarray(lin.A)[8], np.asarray(lin.A)[:, 8]]
    return {"hand_vs_linearize": worst(hand, ctl), "hand_vs_casadi": worst(hand, cas),
            "casadi_vs_linearize": worst(cas, ctl),
            "x_row_col": float(max(np.max(np.abs(v)) for v in xs))}


def zoh_run(Ad: np.ndarray, Bd: np.ndarray, U: np.ndarray) -> np.ndarray:
    """States from rest of x+ = Ad x + Bd u over the inputs ``U`` (one row per step)."""
    x = np.zeros(Ad.shape[0])
    out = [x]
    for u in U:
        x = Ad @ x + Bd @ u
        out.append(x)
    return np.array(out)


def zoh_reference(A: np.ndarray, B: np.ndarray, t: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Continuous response to piecewise-constant U by DOP853 at rtol 1e-13 (restart per piece)."""
    x = np.zeros(A.shape[0])
    out = [x]
    for k in range(len(t) - 1):
        u = U[k]
        s = solve_ivp(lambda _t, v, u=u: A @ v + B @ u, (t[k], t[k + 1]), x, method="DOP853",
                      rtol=1e-13, atol=1e-16)
        x = s.y[:, -1]
        out.append(x)
    return np.array(out)


def state_rel(ref: np.ndarray, other: np.ndarray) -> float:
    """Max over states of max_t |ref - other| / max_t |ref|."""
    scale = np.maximum(np.max(np.abs(ref), axis=0), 1e-300)
    return float(np.max(np.max(np.abs(ref - other), axis=0) / scale))


def dc_column(lp: LinearPlant, theta_H: float, theta_A: float) -> np.ndarray:
    """Column equilibrium [theta_SW, omega_SW, theta_S, omega_S] of the linear model (tau_V = 0)."""
    A, B = lp.A[:4, :4], lp.B[:4]
    return np.linalg.solve(A, -B @ np.array([theta_H, theta_A, 0.0, 0.0]))


def linear_run(lp: LinearPlant, dt: float, n: int, u: np.ndarray) -> np.ndarray:
    """``n`` ZOH steps of ``dt`` s of the linear model from rest under the constant input ``u``."""
    return zoh_run(*zoh(lp.A, lp.B, dt), np.tile(u, (n, 1)))


def nonlinear_outputs(p: PlantParams, xs: np.ndarray) -> np.ndarray:
    return np.array([nl.outputs_numpy(p, x) for x in xs])


def amplitude_study(p: PlantParams, z: Impedances, amplitudes: np.ndarray, dt: float,
                    duration: float, rtol: float, atol: float) -> dict[str, np.ndarray]:
    """Both agents step to the same intent a at t = 0: linear ZOH vs nonlinear CVODES.

    Returns arrays over the amplitudes: ``err`` max |y_nl - y_lin| (m), ``rel``
    err / max |y_lin|, ``ay_nl`` and ``ay_lin`` peak |a_y| (m/s^2).
    """
    lp = linear_plant(p, z)
    n = round(duration / dt)
    t = np.arange(n + 1) * dt
    unit = linear_run(lp, dt, n, np.array([1.0, 1.0, 0.0, 0.0]))  # linear: scale by a
    ay_unit = unit @ lp.C[OUTPUTS.index("a_y")]
    err, rel, ay_nl, ay_lin = [], [], [], []
    for a in amplitudes:
        xl = a * unit
        xn = nl.simulate_cvodes(p, z, t, np.tile([a, a, 0.0, 0.0], (n, 1)), rtol=rtol,
                                atol=atol)
        e = float(np.max(np.abs(xn[:, IY] - xl[:, IY])))
        err.append(e)
        rel.append(e / float(np.max(np.abs(xl[:, IY]))))
        ay_nl.append(float(np.max(np.abs(nonlinear_outputs(p, xn)[:, OUTPUTS.index("a_y")]))))
        ay_lin.append(float(a * np.max(np.abs(ay_unit))))
    return {"a": np.asarray(amplitudes, float), "err": np.array(err), "rel": np.array(rel),
            "ay_nl": np.array(ay_nl), "ay_lin": np.array(ay_lin)}


def fit_order(a: np.ndarray, err: np.ndarray) -> float:
    """Slope of log err against log a (least squares)."""
    return float(np.polyfit(np.log(a), np.log(err), 1)[0])


def crossing(x: np.ndarray, rel: np.ndarray, level: float) -> float:
    """Smallest x (log-log interpolated) at which rel first reaches ``level``; inf if never."""
    order = np.argsort(x)
    x, rel = x[order], rel[order]
    above = np.nonzero(rel >= level)[0]
    if above.size == 0:
        return float("inf")
    i = int(above[0])
    if i == 0:
        return float(x[0])
    lx = np.interp(np.log(level), np.log(rel[i - 1:i + 1]), np.log(x[i - 1:i + 1]))
    return float(np.exp(lx))

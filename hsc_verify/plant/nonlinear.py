"""The nonlinear simulator of model.md: column, global kinematics, Fiala tyres.

State x = [theta_SW, omega_SW, theta_S, omega_S, v_y, r, psi, y, X] (rad,
rad/s, rad, rad/s, m/s, rad/s, rad, m, m); inputs u = [theta_H, theta_A,
tau_V, F_w] (rad, rad, N m, N), the same four as the linear model (F_w: a
crosswind force at ``wind_lever`` m ahead of the centre of gravity). The
forward speed v_x is constant (a speed controller that is not modelled holds
it).

The model is written once symbolically in CasADi (:func:`casadi_rhs`); that
expression is what the production integrator
(:class:`hsc_verify.sim.steppers.NonlinearStepper`, CVODES, built from
:func:`casadi_ode` and :func:`cvodes_options`) and the Jacobian
(:func:`casadi_jacobian`) use. A second,
independent plain-NumPy transcription of the same equations
(:func:`rhs_numpy`) drives the SciPy integration (:func:`simulate_scipy`) and
the python-control system (:func:`nonlinear_iosys`), so that the two
integrations and the two linearisations check each other.

Equations (model.md), with J1 = J_SW + J_H, J2 = J_S + n^2 J_M, n the belt
ratio, delta = theta_S / r_sw, L = l_f + l_r::

    J1 omega_SW' = k_H (theta_H - theta_SW) - b_H omega_SW - K_T (theta_SW - theta_S)
    J2 omega_S'  = K_T (theta_SW - theta_S) + n tau_M + tau_V_total
    tau_M        = clip(k_A (theta_A - n theta_S) - n b_A omega_S, +-motor_torque_limit)
    tau_V_total  = tau_V - eta t F_yf / r_sw            (trail road torque, optional)
    alpha_f = delta - atan2(v_y + l_f r, v_x),   alpha_r = -atan2(v_y - l_r r, v_x)
    m (v_y' + v_x r) = F_yf cos(delta) + F_yr + F_w
    I_z r'           = l_f F_yf cos(delta) - l_r F_yr + wind_lever F_w
    psi' = r,   X' = v_x cos(psi) - v_y sin(psi),   y' = v_x sin(psi) + v_y cos(psi)

Tyres (per axle, static load F_zf = m g l_r / L, F_zr = m g l_f / L): Fiala
brush model, saturating at mu F_z beyond alpha_sl = atan(3 mu F_z / C), or
F_y = C alpha with ``plant.tyre = "linear"``.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import control
import numpy as np
from scipy.integrate import solve_ivp

from ..params import Impedances, PlantParams
from .linear import INPUTS, NU, OUTPUTS, STATES

__all__ = [
    "STATES9",
    "G",
    "casadi_jacobian",
    "casadi_ode",
    "casadi_output_jacobian",
    "casadi_outputs",
    "casadi_rhs",
    "cvodes_options",
    "nonlinear_iosys",
    "outputs_numpy",
    "rhs_numpy",
    "simulate_cvodes",
    "simulate_scipy",
    "tyre_states",
]

#: Gravitational acceleration, m/s^2 (model.md).
G: float = 9.81

#: Names of the nine nonlinear states: the eight lateral ones and X.
STATES9: tuple[str, ...] = (*STATES, "X")


def _loads(p: PlantParams) -> tuple[float, float]:
    """Static axle loads (F_zf, F_zr), N."""
    L = p.l_f + p.l_r
    return p.m * G * p.l_r / L, p.m * G * p.l_f / L


# ---------------------------------------------------------------- CasADi (production)
def _fiala_sx(alpha: Any, C: float, Fz: float, mu: float, tyre: str) -> Any:
    """Lateral force, N, of one axle for slip angle ``alpha`` (rad), symbolic."""
    if tyre == "linear":
        return C * alpha
    t = ca.tan(alpha)
    a_sl = math.atan(3.0 * mu * Fz / C)
    poly = (C * t - C**2 / (3.0 * mu * Fz) * ca.fabs(t) * t
            + C**3 / (27.0 * mu**2 * Fz**2) * t**3)
    return ca.if_else(ca.fabs(alpha) < a_sl, poly, mu * Fz * ca.sign(alpha))


def _model_sx(p: PlantParams, z: Impedances) -> tuple[Any, Any, Any, Any]:
    """Symbols (x, u) and expressions (xdot, outputs) of the model."""
    x = ca.SX.sym("x", 9)
    u = ca.SX.sym("u", NU)
    th_SW, om_SW, th_S, om_S, v_y, r, psi = (x[i] for i in range(7))
    th_H, th_A, tau_V, F_w = u[0], u[1], u[2], u[3]
    n, vx = p.belt_ratio, p.v_x
    Fzf, Fzr = _loads(p)
    delta = th_S / p.steering_ratio
    a_f = delta - ca.atan2(v_y + p.l_f * r, vx)
    a_r = -ca.atan2(v_y - p.l_r * r, vx)
    F_f = _fiala_sx(a_f, p.C_f, Fzf, p.mu, p.tyre)
    F_r = _fiala_sx(a_r, p.C_r, Fzr, p.mu, p.tyre)
    tau_T = p.K_T * (th_SW - th_S)
    tau_M = z.k_A * (th_A - n * th_S) - n * z.b_A * om_S
    if p.motor_torque_limit is not None:
        lim = float(p.motor_torque_limit)
        tau_M = ca.fmin(ca.fmax(tau_M, -lim), lim)
    tau_road = tau_V + p.trail_gain * F_f
    Fy_body = F_f * ca.cos(delta) + F_r
    xdot = ca.vertcat(
        om_SW,
        (z.k_H * (th_H - th_SW) - z.b_H * om_SW - tau_T) / p.J1,
        om_S,
        (tau_T + n * tau_M + tau_road) / p.J2,
        (Fy_body + F_w) / p.m - vx * r,
        (p.l_f * F_f * ca.cos(delta) - p.l_r * F_r + p.wind_lever * F_w) / p.I_z,
        r,
        vx * ca.sin(psi) + v_y * ca.cos(psi),
        vx * ca.cos(psi) - v_y * ca.sin(psi),
    )
    y_out = ca.vertcat(x[7], tau_T, th_SW, th_S, delta, psi, Fy_body / p.m)
    return x, u, xdot, y_out


def casadi_rhs(params: PlantParams, impedances: Impedances) -> ca.Function:
    """The symbolic right-hand side f(x9, u4) -> xdot9.

    Parameters
    ----------
    params, impedances
        Plant parameters (SI units) and the two impedances.

    Returns
    -------
    casadi.Function
        ``f(x, u)`` with x the nine states (rad, rad/s, m/s, m) and u =
        [theta_H (rad), theta_A (rad), tau_V (N m), F_w (N)]; the result is dx/dt.
    """
    x, u, xdot, _ = _model_sx(params, impedances)
    return ca.Function("hsc_rhs", [x, u], [xdot], ["x", "u"], ["xdot"])


def casadi_outputs(params: PlantParams, impedances: Impedances) -> ca.Function:
    """The symbolic outputs h(x9, u4) -> [y, tau_T, theta_SW, theta_S, delta, psi, a_y].

    Units: m, N m, rad, rad, rad, rad, m/s^2 (a_y = (F_yf cos delta + F_yr) / m,
    the tyre part of the lateral acceleration, as the linear model's output).
    """
    x, u, _, y_out = _model_sx(params, impedances)
    return ca.Function("hsc_out", [x, u], [y_out], ["x", "u"], ["y"])


def casadi_jacobian(params: PlantParams, impedances: Impedances, x9: np.ndarray,
                    u4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact (algorithmic) Jacobians A = df/dx (9 x 9), B = df/du (9 x 4) at (x9, u4).

    Parameters
    ----------
    x9
        State (9,), units as :data:`STATES9`.
    u4
        Input (4,): rad, rad, N m, N.
    """
    x, u, xdot, _ = _model_sx(params, impedances)
    f = ca.Function("hsc_jac", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    A, B = f(np.asarray(x9, float), np.asarray(u4, float))
    return np.array(A), np.array(B)


def casadi_output_jacobian(params: PlantParams, impedances: Impedances, x9: np.ndarray,
                           u4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact output Jacobians C = dh/dx (7 x 9), D = dh/du (7 x 4) at (x9, u4)."""
    x, u, _, y_out = _model_sx(params, impedances)
    f = ca.Function("hsc_ojac", [x, u], [ca.jacobian(y_out, x), ca.jacobian(y_out, u)])
    C, D = f(np.asarray(x9, float), np.asarray(u4, float))
    return np.array(C), np.array(D)


def cvodes_options(rtol: float, atol: float) -> dict[str, Any]:
    """The CVODES options of every integration of the model (BDF, direct Newton).

    Parameters
    ----------
    rtol, atol
        Relative and absolute tolerances; 0 < rtol < 1 and atol > 0.

    Raises
    ------
    ValueError
        For tolerances outside those ranges.
    """
    if not (0.0 < rtol < 1.0 and atol > 0.0):
        raise ValueError(f"rtol = {rtol}, atol = {atol}: need 0 < rtol < 1 and atol > 0")
    return {"reltol": float(rtol), "abstol": float(atol), "max_num_steps": 200_000,
            "linear_multistep_method": "bdf", "newton_scheme": "direct"}


def casadi_ode(params: PlantParams, impedances: Impedances) -> dict[str, Any]:
    """The model as CasADi's ODE problem ``{"x": x9, "p": u4, "ode": xdot}``.

    The input u4 = [theta_H, theta_A, tau_V, F_w] (rad, rad, N m, N) is the integrator's parameter,
    held over each integration (``casadi.integrator(name, "cvodes", ode, ...)``).
    """
    x, u, xdot, _ = _model_sx(params, impedances)
    return {"x": x, "p": u, "ode": xdot}


def _check_grid(t_grid: np.ndarray, u_steps: np.ndarray, x0: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(t_grid, float).ravel()
    if t.size < 2 or not np.all(np.diff(t) > 0) or not np.all(np.isfinite(t)):
        raise ValueError("t_grid: must be a finite strictly increasing grid of >= 2 times (s)")
    U = np.asarray(u_steps, float)
    if U.shape != (t.size - 1, NU):
        raise ValueError(f"u_steps: shape {U.shape}, must be (len(t_grid) - 1, {NU}) "
                         f"= ({t.size - 1}, {NU})")
    x = np.zeros(9) if x0 is None else np.asarray(x0, float).reshape(9)
    return t, U, x


def simulate_cvodes(params: PlantParams, impedances: Impedances, t_grid: np.ndarray,
                    u_steps: np.ndarray, x0: np.ndarray | None = None, rtol: float = 1e-8,
                    atol: float = 1e-10) -> np.ndarray:
    """Integrate the CasADi model with CVODES on a grid with piecewise-constant input.

    Parameters
    ----------
    t_grid
        Times t_0 < t_1 < ... < t_N, s.
    u_steps
        (N, 4): the input [theta_H, theta_A, tau_V, F_w] (rad, rad, N m, N)
        held on [t_k, t_{k+1}).
    x0
        Initial nine-state (default rest).
    rtol, atol
        CVODES tolerances.

    Returns
    -------
    ndarray (N + 1, 9)
        The states at every grid time, the first row x0.
    """
    t, U, x = _check_grid(t_grid, u_steps, x0)
    dae = casadi_ode(params, impedances)
    opts = cvodes_options(rtol, atol)
    cache: dict[tuple[float, ...], ca.Function] = {}
    out = np.empty((t.size, 9))
    out[0] = x
    for k, j in _segments(U):
        # restart at every change of the input: the right-hand side jumps there
        tout = tuple(float(v) for v in t[k + 1:j + 1] - t[k])
        if tout not in cache:
            cache[tout] = ca.integrator(f"hsc_seg{len(cache)}", "cvodes", dae, 0.0,
                                        list(tout), opts)
        out[k + 1:j + 1] = np.array(cache[tout](x0=x, p=U[k])["xf"]).T
        x = out[j].copy()
    return out


def _segments(U: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [k, j) of equal rows of U (the input's constant pieces)."""
    runs = []
    k, N = 0, U.shape[0]
    while k < N:
        j = k + 1
        while j < N and np.array_equal(U[j], U[k]):
            j += 1
        runs.append((k, j))
        k = j
    return runs


# ---------------------------------------------------------------- NumPy (independent check)
def _fiala_np(alpha: float, C: float, Fz: float, mu: float, tyre: str) -> float:
    """Lateral force, N, of one axle for slip angle ``alpha`` (rad)."""
    if tyre == "linear":
        return C * alpha
    if abs(alpha) >= math.atan(3.0 * mu * Fz / C):
        return math.copysign(mu * Fz, alpha)
    t = math.tan(alpha)
    s = 3.0 * mu * Fz
    return C * t - C * C / s * abs(t) * t + C**3 / (s * s * 3.0) * t**3


def _slips_np(p: PlantParams, x: np.ndarray) -> tuple[float, float, float]:
    """(delta, alpha_f, alpha_r) at state x, rad."""
    delta = x[2] / p.steering_ratio
    a_f = delta - math.atan2(x[4] + p.l_f * x[5], p.v_x)
    a_r = -math.atan2(x[4] - p.l_r * x[5], p.v_x)
    return delta, a_f, a_r


def _forces_np(p: PlantParams, x: np.ndarray) -> tuple[float, float, float]:
    """(delta rad, F_yf N, F_yr N) at state x."""
    Fzf, Fzr = _loads(p)
    delta, a_f, a_r = _slips_np(p, x)
    return (delta, _fiala_np(a_f, p.C_f, Fzf, p.mu, p.tyre),
            _fiala_np(a_r, p.C_r, Fzr, p.mu, p.tyre))


def tyre_states(params: PlantParams, xs: np.ndarray) -> np.ndarray:
    """Slips, forces and friction use of both axles along a trajectory (NumPy model).

    Parameters
    ----------
    params
        Plant parameters.
    xs
        (N, >= 8) states (the lateral ones first; X is not read).

    Returns
    -------
    ndarray (N, 6)
        [alpha_f, alpha_r (rad), F_yf, F_yr (N), |F_yf| / (mu F_zf), |F_yr| / (mu F_zr)]
        per sample; the last two are 1 where the Fiala tyre is saturated.
    """
    xs = np.atleast_2d(np.asarray(xs, float))
    Fzf, Fzr = _loads(params)
    out = np.empty((xs.shape[0], 6))
    for k, x in enumerate(xs):
        _, a_f, a_r = _slips_np(params, x)
        _, F_f, F_r = _forces_np(params, x)
        out[k] = (a_f, a_r, F_f, F_r, abs(F_f) / (params.mu * Fzf),
                  abs(F_r) / (params.mu * Fzr))
    return out


def rhs_numpy(params: PlantParams, impedances: Impedances, x: np.ndarray,
              u: np.ndarray) -> np.ndarray:
    """Plain-NumPy right-hand side, written independently of :func:`casadi_rhs`.

    Parameters
    ----------
    x
        Nine-state (9,): rad, rad/s, rad, rad/s, m/s, rad/s, rad, m, m.
    u
        [theta_H, theta_A, tau_V, F_w]: rad, rad, N m, N.

    Returns
    -------
    ndarray (9,)
        dx/dt.
    """
    p, z = params, impedances
    th_SW, om_SW, th_S, om_S, v_y, r, psi = (float(x[i]) for i in range(7))
    th_H, th_A, tau_V, F_w = (float(u[i]) for i in range(4))
    n = p.belt_ratio
    delta, F_f, F_r = _forces_np(p, np.asarray(x, float))
    tau_T = p.K_T * (th_SW - th_S)
    tau_M = z.k_A * (th_A - n * th_S) - n * z.b_A * om_S
    if p.motor_torque_limit is not None:
        tau_M = min(max(tau_M, -p.motor_torque_limit), p.motor_torque_limit)
    cd = math.cos(delta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        om_SW,
        (z.k_H * (th_H - th_SW) - z.b_H * om_SW - tau_T) / (p.J_SW + p.J_H),
        om_S,
        (tau_T + n * tau_M + tau_V + p.trail_gain * F_f) / (p.J_S + n * n * p.J_M),
        (F_f * cd + F_r + F_w) / p.m - p.v_x * r,
        (p.l_f * F_f * cd - p.l_r * F_r + p.wind_lever * F_w) / p.I_z,
        r,
        p.v_x * sp + v_y * cp,
        p.v_x * cp - v_y * sp,
    ])


def outputs_numpy(params: PlantParams, x: np.ndarray) -> np.ndarray:
    """[y m, tau_T N m, theta_SW rad, theta_S rad, delta rad, psi rad, a_y m/s^2] at x."""
    delta, F_f, F_r = _forces_np(params, np.asarray(x, float))
    return np.array([x[7], params.K_T * (x[0] - x[2]), x[0], x[2], delta, x[6],
                     (F_f * math.cos(delta) + F_r) / params.m])


def simulate_scipy(params: PlantParams, impedances: Impedances, t_grid: np.ndarray,
                   u_steps: np.ndarray, x0: np.ndarray | None = None, rtol: float = 1e-8,
                   atol: float = 1e-10, method: str = "Radau") -> np.ndarray:
    """Integrate the NumPy model with SciPy's implicit ``solve_ivp`` (independent check).

    The integration restarts at every change of the input (the right-hand
    side is discontinuous there) and reports the grid times in between; the
    Jacobian is SciPy's own finite-difference estimate, so nothing is shared
    with the CasADi model.

    Parameters
    ----------
    t_grid, u_steps, x0, rtol, atol
        As :func:`simulate_cvodes`.
    method
        ``"Radau"`` or ``"BDF"`` (stiff torsion mode).

    Returns
    -------
    ndarray (N + 1, 9)
    """
    if method not in ("Radau", "BDF"):
        raise ValueError(f"method = {method!r}: must be 'Radau' or 'BDF' (implicit)")
    t, U, x = _check_grid(t_grid, u_steps, x0)
    out = np.empty((t.size, 9))
    out[0] = x
    for k, j in _segments(U):
        u = U[k].copy()
        sol = solve_ivp(lambda _t, s, u=u: rhs_numpy(params, impedances, s, u),
                        (t[k], t[j]), x, method=method, t_eval=t[k + 1:j + 1],
                        rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"simulate_scipy: {method} failed on [{t[k]}, {t[j]}] s: "
                               f"{sol.message}")
        out[k + 1:j + 1] = sol.y.T
        x = sol.y[:, -1].copy()
    return out


def nonlinear_iosys(params: PlantParams, impedances: Impedances) -> control.NonlinearIOSystem:
    """The nonlinear plant as a named python-control system (NumPy right-hand side).

    States :data:`STATES9`, inputs ``theta_H, theta_A, tau_V, F_w`` and the outputs of
    :data:`hsc_verify.plant.linear.OUTPUTS`, so ``control.linearize(sys, x0, u0,
    copy_names=True)`` can be compared entry by entry with the hand-built model.
    """

    def updfcn(_t: float, x: np.ndarray, u: np.ndarray, _params: Any = None) -> np.ndarray:
        return rhs_numpy(params, impedances, x, u)

    def outfcn(_t: float, x: np.ndarray, _u: np.ndarray, _params: Any = None) -> np.ndarray:
        return outputs_numpy(params, x)

    return control.nlsys(updfcn, outfcn, states=list(STATES9),
                         inputs=list(INPUTS), outputs=list(OUTPUTS), name="hsc_nonlinear")

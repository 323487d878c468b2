"""The linear plant: steering column, two impedances, single-track vehicle.

State x = [theta_SW, omega_SW, theta_S, omega_S, v_y, r, psi, y] (rad, rad/s,
rad, rad/s, m/s, rad/s, rad, m); inputs u = [theta_H, theta_A, tau_V, F_w]
(rad, rad, N m, N): the two intents, the road torque on the shaft and a
crosswind force at ``PlantParams.wind_lever`` metres ahead of the centre of
gravity (conflicts.md, road disturbances). Built by hand from the equations of
model.md; the nonlinear simulator is independent and is checked against it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..params import Impedances, PlantParams

if TYPE_CHECKING:
    import control

    from .discrete import DiscretePlant

__all__ = [
    "INPUTS",
    "IY",
    "NU",
    "NX",
    "OUTPUTS",
    "STATES",
    "LinearPlant",
    "linear_plant",
]

STATES: tuple[str, ...] = ("theta_SW", "omega_SW", "theta_S", "omega_S", "v_y", "r", "psi", "y")
#: Inputs: intents theta_H, theta_A (rad), road torque tau_V (N m), crosswind F_w (N).
INPUTS: tuple[str, ...] = ("theta_H", "theta_A", "tau_V", "F_w")
OUTPUTS: tuple[str, ...] = ("y", "tau_T", "theta_SW", "theta_S", "delta", "psi", "a_y")
IY = STATES.index("y")
#: Number of states and of inputs of the linear model.
NX: int = len(STATES)
NU: int = len(INPUTS)
#: Inputs before F_w (theta_H, theta_A, tau_V): discretised together, as they always were.
_NU_ROAD: int = INPUTS.index("F_w")


def _matrices(p: PlantParams, z: Impedances) -> tuple[np.ndarray, ...]:
    n = p.belt_ratio
    J1, J2 = p.J1, p.J2
    vx, rsw = p.v_x, p.steering_ratio
    A = np.zeros((NX, NX))
    B = np.zeros((NX, NU))
    # column
    A[0, 1] = 1.0
    A[1, 0] = -(z.k_H + p.K_T) / J1
    A[1, 1] = -z.b_H / J1
    A[1, 2] = p.K_T / J1
    B[1, 0] = z.k_H / J1
    A[2, 3] = 1.0
    A[3, 0] = p.K_T / J2
    A[3, 2] = -(p.K_T + n * n * z.k_A) / J2
    A[3, 3] = -n * n * z.b_A / J2
    B[3, 1] = n * z.k_A / J2
    B[3, 2] = 1.0 / J2
    # tyre forces are linear in (theta_S, v_y, r):  F = dF/dx . x
    dFf = np.zeros(NX)
    dFf[2] = p.C_f / rsw
    dFf[4] = -p.C_f / vx
    dFf[5] = -p.C_f * p.l_f / vx
    dFr = np.zeros(NX)
    dFr[4] = -p.C_r / vx
    dFr[5] = p.C_r * p.l_r / vx
    A[4] = (dFf + dFr) / p.m
    A[4, 5] -= vx
    A[5] = (p.l_f * dFf - p.l_r * dFr) / p.I_z
    # crosswind F_w at wind_lever ahead of the CG: m (v_y' + v_x r) += F_w, I_z r' += lever F_w
    B[4, 3] = 1.0 / p.m
    B[5, 3] = p.wind_lever / p.I_z
    A[6, 5] = 1.0
    A[7, 4] = 1.0
    A[7, 6] = vx
    # optional self-aligning road torque tau_V = -eta t F_yf / r_sw on the shaft
    A[3] += p.trail_gain * dFf / J2
    C = np.zeros((len(OUTPUTS), NX))
    C[0, 7] = 1.0
    C[1, 0], C[1, 2] = p.K_T, -p.K_T
    C[2, 0] = 1.0
    C[3, 2] = 1.0
    C[4, 2] = 1.0 / rsw
    C[5, 6] = 1.0
    C[6] = (dFf + dFr) / p.m  # lateral acceleration v_y' + v_x r, m/s^2
    D = np.zeros((len(OUTPUTS), NU))
    return A, B, C, D


@dataclass(frozen=True)
class LinearPlant:
    """The continuous linear model and its named python-control system."""

    params: PlantParams
    impedances: Impedances
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def sys(self) -> control.StateSpace:
        """The python-control ``StateSpace`` with named signals."""
        import control  # imported here: it costs ~1 s, and runs never need it

        return control.ss(self.A, self.B, self.C, self.D, states=list(STATES),
                          inputs=list(INPUTS), outputs=list(OUTPUTS), name="hsc_linear")

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold (Ad (NX, NX), Bd (NX, NU)) at step ``dt`` (s).

        Ad and the columns of theta_H, theta_A, tau_V come from the same block
        exponential as before the F_w input existed (so results that do not
        use F_w are bit-for-bit unchanged: one more column can change the
        rounding of ``expm``); the F_w column comes from a second exact ZOH.
        """
        from .discrete import zoh

        Ad, Bd = zoh(self.A, self.B[:, :_NU_ROAD], dt)
        _, Bw = zoh(self.A, self.B[:, _NU_ROAD:], dt)
        return Ad, np.hstack([Bd, Bw])

    def discrete(self, dt: float) -> DiscretePlant:
        """The exact ZOH model (:meth:`discretize`) at step ``dt`` (s), a :class:`DiscretePlant`."""
        from .discrete import DiscretePlant

        Ad, Bd = self.discretize(dt)
        return DiscretePlant(Ad, Bd, float(dt))

    def steady_state(self, theta_H: float, theta_A: float) -> dict[str, float]:
        """Exact column steady state for constant intents (tau_V = 0, no trail).

        The three springs act in series: with the automation referred to the
        shaft (stiffness n^2 k_A, rest angle theta_A / n),
        tau_T = (theta_H - theta_A/n) / (1/k_H + 1/K_T + 1/(n^2 k_A)).
        model.md's forms (theta_S = (k_H th_H + k_A th_A)/(k_H + k_A),
        tau_T = k_H k_A/(k_H + k_A) (th_H - th_A)) are its rigid-column limit
        K_T -> infinity; see :meth:`steady_state_rigid`.
        """
        z, p = self.impedances, self.params
        n = p.belt_ratio
        tau = (theta_H - theta_A / n) / (1 / z.k_H + 1 / p.K_T + 1 / (n * n * z.k_A))
        th_S = theta_A / n + tau / (n * n * z.k_A)
        return {"theta_S": th_S, "theta_SW": th_S + tau / p.K_T, "tau_T": tau}

    def steady_state_rigid(self, theta_H: float, theta_A: float) -> dict[str, float]:
        """model.md's closed forms (rigid torsion bar), general belt ratio n."""
        z, n = self.impedances, self.params.belt_ratio
        kA = n * n * z.k_A
        th_S = (z.k_H * theta_H + n * z.k_A * theta_A) / (z.k_H + kA)
        return {"theta_S": th_S, "tau_T": z.k_H * kA / (z.k_H + kA) * (theta_H - theta_A / n)}


def linear_plant(params: PlantParams, impedances: Impedances) -> LinearPlant:
    """Build the linear plant of model.md for one set of impedances."""
    A, B, C, D = _matrices(params, impedances)
    return LinearPlant(params, impedances, A, B, C, D)

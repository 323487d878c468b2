"""Small one-port systems with known passivity answers and random matrices, shared by the
analysis tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hsc_verify.analysis.ports import PortSystem


def one_port(A, B, C, D=0.0, name="test") -> PortSystem:
    """A SISO :class:`PortSystem` from nested lists (states named x0, x1, ...)."""
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    return PortSystem(name, A, np.asarray(B, float).reshape(n, 1),
                      np.asarray(C, float).reshape(1, n), np.array([[float(D)]]),
                      tuple(f"x{i}" for i in range(n)))


def msd(m: float, b: float, k: float, output: str, D: float = 0.0) -> PortSystem:
    """Mass-spring-damper, force input (N), velocity (m/s) or position (m) output."""
    A = [[0.0, 1.0], [-k / m, -b / m]]
    B = [0.0, 1.0 / m]
    C = [0.0, 1.0] if output == "velocity" else [1.0, 0.0]
    return one_port(A, B, C, D, f"msd-{output}")


def double_lag() -> PortSystem:
    """G = 1/(s+1)^2: Re G = (1 - w^2)/(1 + w^2)^2, index -1/8 at w = sqrt(3)."""
    return one_port([[-1.0, 1.0], [0.0, -1.0]], [0.0, 1.0], [1.0, 0.0])


def random_matrices(n: int, m: int):
    """Hypothesis: five matrices (n × n three times, n × m, m × m), entries in [−2, 2]."""
    # entries 0 or of magnitude ≥ 1e-3 (subnormal data would make G's scale underflow)
    el = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False).map(
        lambda x: 0.0 if abs(x) < 1e-3 else x)
    return st.tuples(arrays(np.float64, (n, n), elements=el),
                     arrays(np.float64, (n, n), elements=el),
                     arrays(np.float64, (n, n), elements=el),
                     arrays(np.float64, (n, m), elements=el),
                     arrays(np.float64, (m, m), elements=el))


SIZES = st.tuples(st.integers(1, 4), st.integers(1, 2))

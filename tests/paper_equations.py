"""The paper's equations written out independently of the package (the tests' ground truth)."""

import numpy as np

m1 = m2 = 1.0
l1 = 1.0
r1 = r2 = 0.5
I1 = I2 = 1.0
g = 9.81


def paper_dynamics(x, T):
    """Eqs. A.1–A.10 (with the parentheses of A.9/A.10 restored), solved for the accelerations."""
    th1, th2, dth1, dth2 = x
    d11 = m1 * r1**2 + m2 * l1**2 + m2 * r2**2 + 2 * m2 * l1 * r2 * np.cos(th2) + I1 + I2
    d12 = m2 * r2**2 + m2 * l1 * r2 * np.cos(th2) + I2
    d21 = d12
    d22 = m2 * r2**2 + I2
    h1 = -m2 * l1 * r2 * (2 * dth1 + dth2) * dth2 * np.sin(th2)
    h2 = m2 * l1 * r2 * dth1**2 * np.sin(th2)
    phi1 = (m1 * r1 + m2 * l1) * g * np.sin(th1) + m2 * r2 * g * np.sin(th1 + th2)
    phi2 = m2 * r2 * g * np.sin(th1 + th2)
    acc = np.linalg.solve([[d11, d12], [d21, d22]], [-h1 - phi1, T - h2 - phi2])
    return np.array([dth1, dth2, acc[0], acc[1]])


def wrap(a):
    """Angles to (-π, π], written out independently of the package."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2 * np.pi)


def wrap_state(dx):
    """An acrobot state difference with both angles wrapped to (-π, π]."""
    out = np.array(dx, dtype=float)
    out[..., :2] = wrap(out[..., :2])
    return out

"""Standard ILC problems posed the way other ILC packages pose them, y = G_r r + G_u u.

:func:`double_mass_problem` is the benchmark of the ControlSystems.jl ILC tutorial (also used
in the tests of IterativeLearningControl.jl): a motor and a load coupled by a spring and
damper, a poorly tuned PID in closed loop, sample time 0.02 s, horizon 3 pi s and the
"funnysin" reference. There the ILC signal a is added to the reference, so G_r = G_u = the
closed loop. The "actual" plant has 50 % more load inertia (Jl = 1.5) than the model.
Running it through :meth:`supercav.ilc.lifted.ILCProblem.from_systems` shows that the library
takes such a problem unchanged.
"""

from __future__ import annotations

import control
import numpy as np

__all__ = ["double_mass_model", "double_mass_closed_loop", "funnysin", "double_mass_problem"]


def double_mass_model(Jm=1.0, Jl=1.0, k=100.0, c0=1.0, c1=1.0, c2=1.0) -> control.StateSpace:
    """Motor (inertia Jm) and load (Jl) with a spring k and dampers c0, c1, c2; output: motor angle."""
    A = np.array([[0.0, 1, 0, 0],
                  [-k / Jm, -(c1 + c0) / Jm, k / Jm, c1 / Jm],
                  [0, 0, 0, 1],
                  [k / Jl, c1 / Jl, -k / Jl, -(c1 + c2) / Jl]])
    B = np.array([[0.0], [1 / Jm], [0], [0]])
    C = np.array([[1.0, 0, 0, 0]])
    return control.ss(A, B, C, 0)


def double_mass_closed_loop(Jl=1.0, Ts=0.02) -> control.TransferFunction:
    """ZOH closed loop feedback(G C) with the tutorial's series PID and derivative filter.

    C = kp (1 + ki / s)(1 + kd s) / (0.02 s + 1) with kp = 10, ki = 1, kd = 1 (the series
    form of ControlSystems.jl's ``pid(kp=10, ki=1, kd=1, series=true)``, as read here).
    """
    s = control.tf("s")
    C = 10 * (1 + 1 / s) * (1 + s) / (0.02 * s + 1)
    cl = control.feedback(control.tf(double_mass_model(Jl=Jl)) * C, 1)
    return control.c2d(control.minreal(cl, verbose=False), Ts, method="zoh")


def funnysin(x):
    """The tutorial's reference: a sine with flattened peaks and steep zero crossings."""
    x = np.sin(x)
    return np.sign(x) * ((np.abs(x) + 0.01) ** 0.2 - 0.01 ** 0.2)


def double_mass_problem(Jl=1.0, Ts=0.02, T=3 * np.pi):
    """(G_r, G_u, r, t) of the benchmark: ILC adjusts the reference, so G_r = G_u."""
    G = double_mass_closed_loop(Jl=Jl, Ts=Ts)
    t = np.arange(0.0, T + 1e-12, Ts)
    return G, G, funnysin(t), t

"""Mass properties of the benchmark body: a uniform cone (nose) followed by a cylinder.

Used to derive the ``mass``, ``pitch_inertia``, ``cavitator_arm`` and ``fin_position``
entries of ``data/vehicles/dzielski_kurdila.toml`` (Dzielski & Kurdila 2003 geometry); the
test suite checks the file against these functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import integrate

__all__ = ["MassProperties", "cone_cylinder_mass_properties"]


@dataclass(frozen=True)
class MassProperties:
    """Mass properties of an axisymmetric body (SI units).

    Attributes
    ----------
    mass : float
        kg.
    cg_from_nose : float
        m, distance of the centre of gravity behind the nose tip.
    pitch_inertia : float
        kg m^2, I_yy about the centre of gravity.
    """

    mass: float
    cg_from_nose: float
    pitch_inertia: float


def cone_cylinder_mass_properties(radius_m: float, length_m: float, density_kg_m3: float,
                                  cone_fraction: float = 1.0 / 3.0) -> MassProperties:
    """Mass, CG and pitch inertia of a uniform cone-plus-cylinder body, by quadrature.

    The body's radius grows linearly from 0 at the nose tip to ``radius_m`` at
    ``cone_fraction * length_m`` and stays constant to the tail. Each thin disk of radius r
    and mass dm contributes dm ((x - x_cg)^2 + r^2 / 4) to I_yy.

    Parameters
    ----------
    radius_m, length_m : float
        Body radius and length in m.
    density_kg_m3 : float
        Body density in kg/m^3 (the benchmark uses twice water's density).
    cone_fraction : float
        Nose-cone length as a fraction of the body length.

    Returns
    -------
    MassProperties

    Examples
    --------
    >>> p = cone_cylinder_mass_properties(0.0508, 1.8, 2000.0)
    >>> round(p.mass, 2), round(p.cg_from_nose / 1.8, 4)  # 17/28 = 0.6071
    (22.7, 0.6071)
    """
    lc = cone_fraction * length_m

    def r(x):
        return radius_m * min(x / lc, 1.0)

    def dm(x):  # mass per unit length, kg/m
        return density_kg_m3 * np.pi * r(x) ** 2

    pts = [lc]
    mass = integrate.quad(dm, 0.0, length_m, points=pts, epsabs=0, epsrel=1e-13)[0]
    first = integrate.quad(lambda x: x * dm(x), 0.0, length_m, points=pts, epsabs=0, epsrel=1e-13)[0]
    x_cg = first / mass
    inertia = integrate.quad(lambda x: dm(x) * ((x - x_cg) ** 2 + r(x) ** 2 / 4.0), 0.0, length_m,
                             points=pts, epsabs=0, epsrel=1e-13)[0]
    return MassProperties(mass=mass, cg_from_nose=x_cg, pitch_inertia=inertia)

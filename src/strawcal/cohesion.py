"""JKR surface energy (J/m2) -> LIGGGHTS ``cohesion sjkr`` energy density (J/m3).

LIGGGHTS-PUBLIC 3.8.0 has no surface-energy JKR model. ``cohesion sjkr`` adds a normal
force F = k A, with A the sphere-sphere intersection area, A ~ pi a^2 ~ 2 pi R* delta for a
small overlap delta (doc page ``gran_cohesion_sjkr``). The paper's EDEM model
(Hertz-Mindlin with JKR, section 2.3.2) instead has a pull-off force 1.5 pi gamma R*.

Conversion used here ("pulloff"): choose k so that the *peak net tensile force* of a
Hertz + sjkr contact equals the JKR pull-off force. With the Hertz repulsion
(4/3) E* sqrt(R*) delta^1.5, the net attraction 2 pi k R* delta - (4/3) E* sqrt(R*) delta^1.5
peaks at delta = pi^2 k^2 R* / E*^2 with value (2/3) pi^3 k^3 R*^2 / E*^2. Setting that
equal to 1.5 pi gamma R* gives

    k = (9 gamma E*^2 / (4 pi^2 R*)) ** (1/3)

Consequences a user must know: k grows with E*^(2/3) and with R*^(-1/3), so it is a
property of the *particle model*, not of the material alone; at the wheat straw's
E = 2.6 MPa and r = 2 mm, gamma = 0.03 J/m2 gives k ~ 24,000 J/m3, strong enough for a
filled cylinder column to stand (LIGGGHTS_NOTES.md). Reports state this conversion.

Reduced fidelities shrink the cylinder by a factor s but keep the particles. A cohesive
heap's stability goes with c / (rho g H) (the critical height of a cohesive slope is
proportional to c / (rho g)), so a smaller heap stands more easily. To keep that ratio the
deck multiplies k by the fidelity's ``cohesion_scale`` (default: s, i.e. 1 at ``standard``).
"""

from __future__ import annotations

import math

from .config import Material


def effective_modulus(a: Material, b: Material) -> float:
    """E* = 1 / ((1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b), in Pa."""
    return 1.0 / ((1 - a.poisson_ratio**2) / a.youngs_modulus_pa
                  + (1 - b.poisson_ratio**2) / b.youngs_modulus_pa)


def effective_radius(r1_m: float, r2_m: float | None) -> float:
    """R* = r1 r2 / (r1 + r2); ``r2_m=None`` is a flat wall (R* = r1)."""
    if r2_m is None:
        return r1_m
    return r1_m * r2_m / (r1_m + r2_m)


def sjkr_energy_density(surface_energy_j_m2: float, e_star_pa: float, r_star_m: float) -> float:
    """The sjkr cohesion energy density k (J/m3) matching the JKR pull-off force.

    >>> round(sjkr_energy_density(0.03, 2.6e6 / (2 * (1 - 0.3**2)), 1e-3))
    24077
    """
    if surface_energy_j_m2 <= 0:
        return 0.0
    return (9.0 * surface_energy_j_m2 * e_star_pa**2 / (4.0 * math.pi**2 * r_star_m)) ** (1.0 / 3.0)


def pulloff_force(surface_energy_j_m2: float, r_star_m: float) -> float:
    """The JKR pull-off force 1.5 pi gamma R* (N)."""
    return 1.5 * math.pi * surface_energy_j_m2 * r_star_m


def peak_sjkr_tensile_force(k_j_m3: float, e_star_pa: float, r_star_m: float) -> float:
    """Peak net attraction of a Hertz + sjkr contact, (2/3) pi^3 k^3 R*^2 / E*^2 (N)."""
    return (2.0 / 3.0) * math.pi**3 * k_j_m3**3 * r_star_m**2 / e_star_pa**2


CONVERSION_TEXT = (
    "JKR surface energy gamma (J/m2) is converted to the LIGGGHTS sjkr cohesion energy "
    "density k (J/m3) by matching the JKR pull-off force 1.5*pi*gamma*R* with the peak net "
    "tensile force of a Hertz+sjkr contact: k = (9*gamma*E*^2/(4*pi^2*R*))^(1/3), per contact "
    "pair (straw-straw R* = r/2, straw-steel R* = r); at reduced fidelities k is also multiplied "
    "by the cylinder scale (cohesive similarity: heap stability goes with c/(rho g H))."
)

"""Straw particle models and apparatus geometry, written as LIGGGHTS input files.

A hollow straw is a straight chain of equal spheres (a multisphere body) of its class's
mean length. A flattened straw is a ribbon: two such chains side by side at the chain
pitch, so it is about pi/2 times as wide as the tube it was (a squashed tube of diameter d
is pi*d/2 wide) and as thick as one sphere. Each size class of Table 1 becomes a hollow and
a flattened template sharing the class's mass by its hollow fraction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from .config import Config, Fidelity
from .errors import ConfigError


@dataclass(frozen=True)
class StrawTemplate:
    """One multisphere template: the class it stands for and its sphere centres (m)."""

    name: str
    n_spheres: int
    radius_m: float
    spacing_m: float
    mass_fraction: float
    length_m: float
    rows: int = 1
    curvature_rad: float = 0.0  # the centre line's turn from end to end (0: straight)

    def centres(self) -> list[tuple[float, float, float]]:
        """Sphere centres (m): ``rows`` chains along x, side by side in y, centred; a curved
        straw's chains follow a circular arc in the x-z plane of the same length."""
        per_row = self.n_spheres // self.rows
        half, half_w = (per_row - 1) / 2.0, (self.rows - 1) / 2.0
        arc = [(i - half) * self.spacing_m for i in range(per_row)]
        if self.curvature_rad > 0 and per_row > 1:
            bend = (per_row - 1) * self.spacing_m / self.curvature_rad  # the arc's radius
            xz = [(bend * math.sin(s / bend), bend * (1 - math.cos(s / bend))) for s in arc]
            z_mid = sum(z for _, z in xz) / len(xz)
            xz = [(x, z - z_mid) for x, z in xz]
        else:
            xz = [(s, 0.0) for s in arc]
        return [(x, (j - half_w) * self.spacing_m, z) for j in range(self.rows) for x, z in xz]

    def sphere_lines(self) -> list[str]:
        """Lines ``x y z r`` (m) of the sphere centres, the multisphere file's format."""
        return [f"{x:.9e} {y:.9e} {z:.9e} {self.radius_m:.9e}" for x, y, z in self.centres()]


def chain_spheres(length_m: float, radius_m: float, spacing_m: float) -> int:
    """Spheres in a chain whose tip-to-tip length, (n - 1) * spacing + 2 r, comes closest to
    ``length_m``; at least two, as LIGGGHTS' multisphere needs.

    >>> chain_spheres(0.045, 0.002, 0.0021), chain_spheres(0.0036, 0.002, 0.0024)
    (21, 2)
    """
    return max(2, round((length_m - 2 * radius_m) / spacing_m) + 1)


def check_chain_lengths(config: Config) -> None:
    """A ConfigError when a class's chain at a full-size fidelity (``length_scale`` 1, as
    ``standard``) would be more than twice the class's mean length: whole spheres round a
    length, they must not double it. Reduced fidelities shrink the lengths on purpose, and
    their rounding is theirs (the README's fidelity table)."""
    r = config.particles.sphere_radius_mm * 1e-3
    for fid in config.fidelities.values():
        if fid.length_scale < 1.0:
            continue
        spacing = fid.sphere_spacing_ratio * 2.0 * r
        for i, c in enumerate(config.particles.classes):
            length = c.mean_length_mm * 1e-3 * fid.length_scale
            chain = (chain_spheres(length, r, spacing) - 1) * spacing + 2 * r  # tip to tip
            if chain > 2 * length:
                raise ConfigError(
                    f"particles.classes[{i}] ({c.name!r}) is {c.mean_length_mm:g} mm long, but at fidelity "
                    f"{fid.name} a chain of at least two spheres of {config.particles.sphere_radius_mm:g} mm "
                    f"radius is {1e3 * chain:.3g} mm, more than twice as long. Use a smaller "
                    "particles.sphere_radius_mm, or merge the class into a longer one.")


def straw_templates(config: Config, fidelity: Fidelity) -> list[StrawTemplate]:
    """Templates of the size classes at a fidelity (lengths scaled by ``length_scale``).

    The number of spheres per chain is chosen so that the chain's tip-to-tip length matches
    the scaled mean length: length = (n - 1) * spacing + 2 r (at least two spheres). A class
    with hollow fraction h gives a hollow template (mass share h) and a flattened one
    (1 - h); a share of zero gives no template. With ``flattened_shape = "chain"`` each class
    is one chain template. ``curvature_deg`` bends every chain into an arc of that turn.
    """
    r = config.particles.sphere_radius_mm * 1e-3
    spacing = fidelity.sphere_spacing_ratio * 2.0 * r
    flat_rows = 2 if config.particles.flattened_shape == "ribbon" else 1
    bend = math.radians(config.particles.curvature_deg)
    out = []
    for c in config.particles.classes:
        n = chain_spheres(c.mean_length_mm * 1e-3 * fidelity.length_scale, r, spacing)
        tip_to_tip = (n - 1) * spacing + 2 * r
        share = c.mass_percent / 100.0
        if flat_rows == 1:  # "chain": one template per class
            out.append(StrawTemplate(c.name, n, r, spacing, share, tip_to_tip,
                                     curvature_rad=bend))
            continue
        for shape, rows, fraction in (("hollow", 1, c.hollow_fraction),
                                      ("flat", flat_rows, 1.0 - c.hollow_fraction)):
            if fraction > 0:
                out.append(StrawTemplate(f"{c.name}_{shape}", n * rows, r, spacing,
                                         share * fraction, tip_to_tip, rows, bend))
    return out


def tube_stl(radius_m: float, height_m: float, z0_m: float, segments: int = 48) -> str:
    """ASCII STL of an open cylindrical tube (the lifted steel cylinder)."""
    lines = ["solid tube"]
    for i in range(segments):
        t0 = 2 * math.pi * i / segments
        t1 = 2 * math.pi * (i + 1) / segments
        p00 = (radius_m * math.cos(t0), radius_m * math.sin(t0), z0_m)
        p10 = (radius_m * math.cos(t1), radius_m * math.sin(t1), z0_m)
        p01 = (p00[0], p00[1], z0_m + height_m)
        p11 = (p10[0], p10[1], z0_m + height_m)
        for a, b, c in ((p00, p10, p11), (p00, p11, p01)):
            tm = 0.5 * (t0 + t1)
            # normal points to the axis: the side the straw touches
            lines.append(f"facet normal {-math.cos(tm):.6e} {-math.sin(tm):.6e} 0")
            lines.append(" outer loop")
            lines.extend(f"  vertex {p[0]:.9e} {p[1]:.9e} {p[2]:.9e}" for p in (a, b, c))
            lines.append(" endloop")
            lines.append("endfacet")
    lines.append("endsolid tube")
    return "\n".join(lines) + "\n"


def write_inputs(run_dir: Path, templates: list[StrawTemplate], tube_text: str) -> list[str]:
    """Write the clump files and the tube STL into the run directory; return their names."""
    names = []
    for t in templates:
        name = f"straw_{t.name}.multisphere"
        (run_dir / name).write_text(
            f"# strawcal straw class {t.name}: {t.n_spheres} spheres in {t.rows} row(s), r={t.radius_m:g} m, "
            f"spacing {t.spacing_m:g} m, length {t.length_m:g} m, "
            f"curvature {math.degrees(t.curvature_rad):g} deg\n" + "\n".join(t.sphere_lines()) + "\n")
        names.append(name)
    (run_dir / "tube.stl").write_text(tube_text)
    names.append("tube.stl")
    return names

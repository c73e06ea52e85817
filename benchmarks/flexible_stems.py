"""Could strawcal's straws bend? What the Debian LIGGGHTS offers, and what a stem would need.

Two checks on the real binary, then the beam arithmetic the README quotes:

1. a chain of four overlapping spheres joined by ``bond_style harmonic`` bonds
   (``atom_style hybrid sphere molecular``) keeps its 2.1 mm pitch for 10 steps only with
   ``neigh_modify exclude molecule``: without it the granular pair style pushes the bonded,
   overlapping neighbours apart (the special-bond weights do not reach it);
2. ``angle_style harmonic`` is refused ("Invalid angle style"), so a stem that resists
   bending would need a truss of three bonded chains.

Then, for the model's 4 mm tube with a 0.4 mm wall at a bending modulus E of 1-6 GPa (a range
assumed from the literature, not measured here): the bending stiffness EI, how far a 45 mm
stem bends under the whole struck column (simply supported, the bulk density over the
cylinder's 180 mm), and the time step a bonded truss of that stiffness would need
(0.2 sqrt(m / k) per bond, k = 2 EI / (a h^2) for chains a = h = 2.1 mm apart) against
standard's. Usage: ``python benchmarks/flexible_stems.py`` (a few seconds).
"""

import math
import subprocess
import tempfile
from pathlib import Path

from strawcal.config import load_config
from strawcal.runner import find_liggghts

PITCH, RADIUS = 0.0021, 0.002  # m: standard's chain pitch (0.525 of a diameter) and sphere radius

DATA = """strawcal bonded chain

4 atoms
3 bonds
2 atom types
1 bond types
3 extra bond per atom

-0.05 0.05 xlo xhi
-0.05 0.05 ylo yhi
0 0.1 zlo zhi

Atoms

{atoms}

Bonds

1 1 1 2
2 1 2 3
3 1 3 4
"""

DECK = """atom_style hybrid sphere molecular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
read_data data.txt
neighbor 0.002 bin
neigh_modify delay 0 {exclude}
bond_style harmonic
bond_coeff 1 100.0 {pitch}
soft_particles yes
hard_particles yes
fix m1 all property/global youngsModulus peratomtype 2.6e6 2e11
fix m2 all property/global poissonsRatio peratomtype 0.3 0.3
fix m3 all property/global coefficientRestitution peratomtypepair 2 0.5 0.5 0.5 0.5
fix m4 all property/global coefficientFriction peratomtypepair 2 0.5 0.5 0.5 0.5
fix m5 all property/global coefficientRollingFriction peratomtypepair 2 0.1 0.1 0.1 0.1
fix m6 all property/global cohesionEnergyDensity peratomtypepair 2 1000 1000 1000 1000
pair_style gran model hertz tangential history cohesion sjkr rolling_friction epsd2
pair_coeff * *
timestep 1e-5
fix integr all nve/sphere
run 10
write_dump all custom chain.dump id x y z
"""


def _run(liggghts: str, folder: Path, deck: str) -> subprocess.CompletedProcess:
    (folder / "in.chain").write_text(deck)
    # errors="replace": LIGGGHTS' error messages can carry stray non-UTF-8 bytes (seen: 0xa0 in
    # its refusal of angle_style harmonic, 2026-12-21)
    return subprocess.run([liggghts, "-in", "in.chain", "-log", "none", "-echo", "none"], cwd=folder,
                          capture_output=True, text=True, errors="replace", timeout=60)


def _pitch_after(liggghts: str, exclude: bool) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        atoms = "\n".join(f"{i + 1} 1 {i * PITCH:.6f} 0 0.02 {2 * RADIUS} 110 1" for i in range(4))
        (folder / "data.txt").write_text(DATA.format(atoms=atoms))
        out = _run(liggghts, folder, DECK.format(exclude="exclude molecule all" if exclude else "", pitch=PITCH))
        if out.returncode != 0:
            raise SystemExit(f"LIGGGHTS failed on the bonded chain:\n{out.stdout[-2000:]}{out.stderr[-2000:]}")
        rows = (folder / "chain.dump").read_text().splitlines()[-4:]
        xs = sorted(float(r.split()[1]) for r in rows)
        return (xs[-1] - xs[0]) / 3


def _angle_style_refused(liggghts: str) -> bool:
    with tempfile.TemporaryDirectory() as tmp:
        out = _run(liggghts, Path(tmp), "units si\natom_style hybrid sphere molecular\nangle_style harmonic\n")
        return "Invalid angle style" in out.stdout + out.stderr


def main() -> None:
    liggghts = find_liggghts()
    print(f"1. bonded four-sphere chain, pitch {PITCH * 1e3:.2f} mm, after 10 steps of 1e-5 s:")
    for exclude in (True, False):
        print(f"   {'with' if exclude else 'without'} neigh_modify exclude molecule: pitch "
              f"{_pitch_after(liggghts, exclude) * 1e3:.3f} mm")
    print(f"2. angle_style harmonic refused: {_angle_style_refused(liggghts)}")

    cfg = load_config()
    bulk = cfg.straw.bulk_density_kg_m3
    height = cfg.apparatus.cylinder_height_mm * 1e-3
    d_out, wall = 2 * RADIUS, 0.0004
    inertia = math.pi / 64 * (d_out ** 4 - (d_out - 2 * wall) ** 4)
    pressure = bulk * 9.81 * height  # Pa under the whole struck column
    length = 0.045  # m, the longest class
    load = pressure * d_out  # N/m on a stem lying across the load
    mass = 125.89 * 4 / 3 * math.pi * RADIUS ** 3  # kg, a sphere at the corner's matched density
    standard_dt = 1.14e-5  # s, standard's step at that density (the probes' result.json)
    print(f"3. a {d_out * 1e3:g} mm tube with a {wall * 1e3:g} mm wall: I = {inertia:.3g} m4; "
          f"the column's pressure {pressure:.1f} Pa, {load:.3f} N/m on a stem")
    for modulus in (1e9, 6e9):
        ei = modulus * inertia
        sag = 5 * load * length ** 4 / (384 * ei)
        k = 2 * ei / (PITCH * PITCH ** 2)
        dt = 0.2 * math.sqrt(mass / k)
        print(f"   E = {modulus / 1e9:g} GPa: EI = {ei:.3g} N m2; a {length * 1e3:g} mm stem bends "
              f"{sag * 1e6:.2f} um; truss bonds k = {k:.3g} N/m need a step of {dt:.3g} s, "
              f"{standard_dt / dt:.0f} times shorter than standard's {standard_dt:g} s")


if __name__ == "__main__":
    main()

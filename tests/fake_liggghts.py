"""A fake `liggghts` for reliability tests: it plays one behaviour per call, by call number.

Invoked as ``fake_liggghts.py -in in.repose -log log.liggghts ...`` in a run directory, like
the real binary. ``$FAKE_LIGGGHTS_PLAN`` is a JSON object {"call number": behaviour} (calls
counted from 1 in ``$FAKE_LIGGGHTS_STATE``, which also logs "number run-directory" per call);
behaviours: ``ok`` (default), ``crash``, ``hang``, ``garbage``, ``blowup``, ``rest-hang``. An ``ok`` call
writes what the deck would: phase lines in the log, ``filled.dump`` (a column in the
cylinder), for a packing deck (``write_restart``) a stand-in ``packing.restart`` and nothing
more, else ``final.dump`` (a cone whose angle rises with the deck's straw-straw rolling
friction and surface energy), after sleeping ``$FAKE_LIGGGHTS_SLEEP`` seconds. ``rest-hang``
writes that too, then the first rest checkpoint of the deck (``rest_1.dump``) and hangs in the
second, as a run cut off by its timeout while it rests on.
"""

import fcntl
import json
import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np


def next_call() -> int:
    state = Path(os.environ["FAKE_LIGGGHTS_STATE"])
    with open(state, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        fh.seek(0)
        n = len(fh.read().splitlines()) + 1
        fh.write(f"{n} {Path.cwd().name}\n")
    return n


def dump(path: Path, xyz: np.ndarray, radius: float) -> None:
    lo, hi = xyz.min(axis=0) - radius, xyz.max(axis=0) + radius
    rows = "\n".join(f"{i + 1} 1 {x:.6g} {y:.6g} {z:.6g} {radius:g}" for i, (x, y, z) in enumerate(xyz))
    path.write_text(f"ITEM: TIMESTEP\n1000\nITEM: NUMBER OF ATOMS\n{len(xyz)}\nITEM: BOX BOUNDS ff ff ff\n"
                    f"{lo[0]} {hi[0]}\n{lo[1]} {hi[1]}\n{lo[2]} {hi[2]}\n"
                    f"ITEM: ATOMS id type x y z radius\n{rows}\n")


def pile(deck: str, log: Path, rest_hang: bool = False) -> None:
    seed = int(re.search(r"seed (\d+)", deck).group(1))
    rng = np.random.default_rng(seed)
    r, rc, h = 1e-3, 0.0225, 0.045
    n = 2500
    # the filled column: uniform in the cylinder
    t, s = rng.uniform(0, 2 * math.pi, n), rc * np.sqrt(rng.uniform(0, 1, n))
    column = np.c_[s * np.cos(t), s * np.sin(t), rng.uniform(r, h, n)]
    # the pile: a cone of the same volume, uniform inside it (rejection from its bounding cylinder)
    params = dict(re.findall(r"^# (\w+) = (\S+)$", deck, flags=re.M))
    angle = math.radians(20 + 40 * float(params.get("rolling_friction_straw_straw", 0.2))
                         + 100 * float(params.get("jkr_surface_energy", 0.03)) + seed % 3)
    base = (3 * rc**2 * h / math.tan(angle)) ** (1 / 3)
    top = base * math.tan(angle)
    m = 4 * n
    t, s = rng.uniform(0, 2 * math.pi, m), base * np.sqrt(rng.uniform(0, 1, m))
    z = rng.uniform(0, top, m)
    keep = z < top * (1 - s / base)
    cone = np.c_[s * np.cos(t), s * np.sin(t), z + r][keep][:n]
    dump(Path("filled.dump"), column, r)
    if "write_restart" in deck:  # a shared packing: the fill and a stand-in restart file only
        Path("packing.restart").write_text("fake restart\n")
        log.write_text("STRAWCAL phase=settled step=100 vrms=0.001 top=0.04\n"
                       "STRAWCAL phase=filled step=200 top=0.04\nSTRAWCAL phase=done step=200\n")
        return
    dump(Path("final.dump"), cone, r)
    head = ("".join(f"STRAWCAL phase={p} step={k} vrms=0.001 top=0.04\n" for k, p in
                    ((100, "settled"), (200, "filled"), (500, "lifted")))
            + "STRAWCAL phase=rest reached=yes step=1000 vrms=0.001 top=0.03\n")
    if not rest_hang:
        log.write_text(head + "STRAWCAL phase=done step=1000\n")
        return
    first = re.search(r"^variable\s+cp1 equal \$\{lifted\}\+(\d+)$", deck, flags=re.M)
    dump(Path("rest_1.dump"), cone, r)
    log.write_text(head + f"STRAWCAL phase=checkpoint1 step={500 + int(first.group(1))} vrms=1e-6 top=0.03\n")
    Path("rest_2.dump").write_text("ITEM: TIMESTEP\n")  # being written when the run is killed
    time.sleep(3600)


def main() -> int:
    args = sys.argv[1:]
    deck = Path(args[args.index("-in") + 1]).read_text()
    log = Path(args[args.index("-log") + 1]) if "-log" in args else Path("log.liggghts")
    plan = json.loads(os.environ.get("FAKE_LIGGGHTS_PLAN", "{}"))
    behaviour = plan.get(str(next_call()), "ok")
    if behaviour == "crash":
        log.write_text("ERROR: Lost atoms: original 500 current 3 (./src/thermo.cpp:1)\n")
        return 1
    if behaviour == "hang":
        time.sleep(3600)
    if behaviour == "garbage":
        sys.stdout.write(os.urandom(600).hex())
        return 0
    if behaviour == "blowup":
        log.write_text("STRAWCAL phase=settled step=100 vrms=nan top=0.1\n")
        return 0
    time.sleep(float(os.environ.get("FAKE_LIGGGHTS_SLEEP", "0")))
    pile(deck, log, rest_hang=behaviour == "rest-hang")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Python-callable backends for campaign tests (importable as tests.backends)."""

import os
import time
from pathlib import Path

from strawcal.standin import paper_response


def counting(parameters, seed):
    """The paper stand-in, logging every call to $STRAWCAL_TEST_CALLS (one line per call)."""
    log = os.environ.get("STRAWCAL_TEST_CALLS")
    if log:
        with open(log, "a") as fh:
            fh.write(f"{sorted(parameters.items())} {seed}\n")
    time.sleep(float(os.environ.get("STRAWCAL_TEST_SLEEP", "0")))
    return paper_response(parameters, seed)


def flaky(parameters, seed):
    """Fails for high straw-straw restitution, like a crashing simulation."""
    if parameters["restitution_straw_straw"] > 0.3:
        raise RuntimeError("simulated crash")
    return paper_response(parameters, seed)


def calls(path: Path) -> list[str]:
    return path.read_text().splitlines() if path.exists() else []


def standing_at_high_g(parameters, seed):
    """The paper stand-in, but runs with surface energy above 0.07 J/m2 'stand'."""
    if parameters["jkr_surface_energy"] > 0.07:
        return {"status": "standing", "reason": "the column did not collapse"}
    return paper_response(parameters, seed)


def standing_every_fourth_seed(parameters, seed):
    """The paper stand-in, but the column 'stands' for every seed divisible by 4."""
    if seed % 4 == 0:
        return {"status": "standing", "reason": "the column did not collapse"}
    return paper_response(parameters, seed)


def partly_standing_every_third_seed(parameters, seed):
    """The paper stand-in, but for every seed divisible by 3 the column partly stands: two of
    its four silhouette flanks are walls (above 70 deg), and its image angle is their mean
    with the slopes, as a lump of real LIGGGHTS gives."""
    if seed % 3 == 0:
        views = [{"left_deg": 24.0, "right_deg": 84.0}, {"left_deg": 79.0, "right_deg": 30.0}]
        return {"angle_deg": 54.25, "image": {"views": views, "n_flanks": 4}}
    return paper_response(parameters, seed)


def lumps_at_high_b_and_g(parameters, seed):
    """The paper stand-in, but a column with G above 0.075 J/m2 and B above 0.56 partly stands
    (a 58 deg lump with walls): 3 of the 12 Plackett-Burman runs, 1 corner of a CCD in B, G."""
    if parameters["jkr_surface_energy"] > 0.075 and parameters["static_friction_straw_straw"] > 0.56:
        views = [{"left_deg": 26.0, "right_deg": 86.0}, {"left_deg": 82.0, "right_deg": 38.0}]
        return {"angle_deg": 58.0, "image": {"views": views, "n_flanks": 4}}
    return paper_response(parameters, seed)


def two_fidelity_with_lumps(parameters, seed, fidelity="quick"):
    """``two_fidelity``, but at "standard" with G above 0.02 J/m2 every third seed partly
    stands: a lump of 60 deg with walls above 70 deg, as cohesive standard runs give."""
    if fidelity == "standard" and parameters["jkr_surface_energy"] > 0.02 and seed % 3 == 0:
        views = [{"left_deg": 25.0, "right_deg": 85.0}, {"left_deg": 80.0, "right_deg": 30.0}]
        return {"angle_deg": 60.0, "image": {"views": views, "n_flanks": 4}}
    return two_fidelity(parameters, seed, fidelity)


def flaky_then_counting(parameters, seed):
    """Crashes at high restitution while $STRAWCAL_TEST_FLAKY=1; otherwise `counting`."""
    if os.environ.get("STRAWCAL_TEST_FLAKY") == "1" and parameters["restitution_straw_straw"] > 0.3:
        raise RuntimeError("simulated crash")
    return counting(parameters, seed)


def noisy_g_trend(parameters, seed):
    """Like real LIGGGHTS at quick: 15 deg over the G range, seed noise of sd 5 deg."""
    import numpy as np
    rng = np.random.default_rng(seed)
    return 35.0 + 150.0 * (parameters["jkr_surface_energy"] - 0.01) + float(rng.normal(0.0, 5.0))


def g_only(parameters, seed):
    """Only G matters (40 deg over its Table 5 range), with 1 deg of noise drawn from the
    point and the seed: PB finds G alone significant."""
    import hashlib
    import json

    import numpy as np
    key = json.dumps({k: round(float(v), 12) for k, v in sorted(parameters.items())}) + f"{seed}/0"
    rng = np.random.default_rng(int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little"))
    return 30.0 + 400.0 * (parameters["jkr_surface_energy"] - 0.01) + float(rng.normal(0.0, 1.0))


def blocked_g_trend(parameters, seed):
    """15 deg over Table 5's G range, a block effect of a few degrees shared by every point
    with the seed (what a shared packing does) and 1 deg of noise of each (point, seed)."""
    import hashlib
    import json

    import numpy as np
    block = ((seed * 7919) % 13 - 6) * 0.8  # -4.8 .. +4.8 deg, fixed by the seed
    key = hashlib.sha256(json.dumps([sorted(parameters.items()), seed]).encode()).digest()
    own = float(np.random.default_rng(int.from_bytes(key[:8], "little")).normal(0.0, 1.0))
    return 35.0 + 150.0 * (parameters["jkr_surface_energy"] - 0.01) + block + own


def two_fidelity(parameters, seed, fidelity="quick"):
    """A two-fidelity stand-in with a known answer: at "standard" the angle is
    30 + 200 (G - 0.01) + 20 (C - 0.14) with seed noise of sd 3 deg (the target 42.3 lies on
    G = 0.0715 - 0.1 (C - 0.14)); at "quick" it is biased (4 deg lower, 0.8 of the slope) with
    seed noise of sd 2 deg."""
    import numpy as np
    g, c = parameters["jkr_surface_energy"], parameters["rolling_friction_straw_straw"]
    high = 30.0 + 200.0 * (g - 0.01) + 20.0 * (c - 0.14)
    rng = np.random.default_rng([seed, 7 if fidelity == "standard" else 3])
    if fidelity == "standard":
        return high + float(rng.normal(0.0, 3.0))
    return 0.8 * high + 0.2 * 30.0 - 4.0 + float(rng.normal(0.0, 2.0))

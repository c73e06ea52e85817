"""Time the profile extraction on a 4000 x 3000 photo-like image (prints ms per image)."""

import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from strawcal.profile import extract_profile  # noqa: E402
from tests.test_profile import synthetic_pile  # noqa: E402


def main():
    img = synthetic_pile(40.0, 44.0, h=3000, w=4000, height=1800, seed=1)
    extract_profile(img)  # warm-up
    times = []
    for _ in range(10):
        t = time.perf_counter()
        res = extract_profile(img)
        times.append((time.perf_counter() - t) * 1e3)
    print(f"4000x3000 extraction: median {statistics.median(times):.1f} ms, min {min(times):.1f} ms "
          f"over {len(times)} runs; angles L {res.left_deg:.2f} R {res.right_deg:.2f} (true 40/44)")


if __name__ == "__main__":
    main()

"""rollout_stats.py's tests against SciPy 1.17's values (scipy.stats.fisher_exact, binomtest and
its Wilson interval), written down here so that the check needs no SciPy:

    cd models/train && VENV/bin/python tests/rollout_stats_check.py

Exits non-zero naming the first value that differs by more than 1e-9 (1e-6 for the interval).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from rollout_stats import binom_two_sided, fisher_two_sided, wilson  # noqa: E402

# (arguments, SciPy's value)
FISHER = [((33, 40, 15, 15), 0.17089205035930893),  # fisher_exact([[33, 7], [15, 0]])
          ((2, 40, 4, 15), 0.041043061020863456),   # fisher_exact([[2, 38], [4, 11]])
          ((340, 400, 13, 15), 1.0)]                # fisher_exact([[340, 60], [13, 2]])
BINOM = [((3, 14), 0.057373046875), ((10, 14), 0.1795654296875), ((7, 14), 1.0)]  # binomtest(k, n)
WILSON = [((33, 40), (0.6805000966821229, 0.9125458625396408))]  # binomtest(33, 40).proportion_ci("wilson")


def main() -> int:
    for args, want in FISHER:
        got = fisher_two_sided(*args)
        if not math.isclose(got, want, abs_tol=1e-9):
            print(f"FAIL fisher_two_sided{args} = {got}, SciPy {want}")
            return 1
    for args, want in BINOM:
        got = binom_two_sided(*args)
        if not math.isclose(got, want, abs_tol=1e-9):
            print(f"FAIL binom_two_sided{args} = {got}, SciPy {want}")
            return 1
    for args, want in WILSON:
        got = wilson(*args)
        if not all(math.isclose(g, w, abs_tol=1e-6) for g, w in zip(got, want)):
            print(f"FAIL wilson{args} = {got}, SciPy {want}")
            return 1
    print("ok: rollout_stats agrees with SciPy")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How near each training run came to collapsing, from its `--diag FILE.jsonl`, as a table.

    python models/train/diag_summary.py [--after STEP] RUN.jsonl[=LABEL] ...

Per run, over the log lines after STEP (default 100: the first steps move everything): the
largest total gradient norm (a swing shows as a spike: 506 in the one-hot run that collapsed,
docs/experiments/collapse.md), the largest share of g beyond ±0.99, the smallest normalised
softmax entropy (a softmax on one cell has none, and no gradient), the range of the pre-tanh
mean u (the map's level, the direction the position loss is blind to) and the last logged step.
A run healthy to the end has no spike, little saturation and an entropy well above zero.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def summary(rows: list[dict], after: int) -> dict:
    """The near-collapse measures of one run's log lines past `after` (NaN where none logged)."""
    late = [r for r in rows if r.get("step", 0) > after]

    def pick(key: str, f):
        vals = [float(r[key]) for r in late if key in r]
        return f(vals) if vals else math.nan

    sat = [float(r.get("g_sat_neg", 0)) + float(r.get("g_sat_pos", 0)) for r in late]
    return {
        "grad_max": pick("grad_total", max),
        "sat_max": max(sat) if sat else math.nan,
        "entropy_min": pick("entropy", min),
        "level_min": pick("pre_mean", min),
        "level_max": pick("pre_mean", max),
        "last_step": pick("step", max),
    }


def read(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--after", type=int, default=100, help="ignore log lines up to this step (default 100)")
    ap.add_argument("runs", nargs="+", metavar="RUN.jsonl[=LABEL]")
    a = ap.parse_args(argv)
    print("| run | largest gradient norm | most of g beyond ±0.99 | least entropy | level (mean u) | last step |")
    print("|---|---|---|---|---|---|")
    for spec in a.runs:
        path, _, label = spec.partition("=")
        s = summary(read(Path(path)), a.after)
        print(f"| {label or Path(path).stem} | {s['grad_max']:.3g} | {100 * s['sat_max']:.1f} % | "
              f"{s['entropy_min']:.2g} | {s['level_min']:.2f} … {s['level_max']:.2f} | {s['last_step']:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

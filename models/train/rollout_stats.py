"""How sure a rollout figure is, and whether two bundles differ: reads `mial eval rollout --json`
files and prints each one's success with a 95 % interval, what the failures were, and, for two
or more files on the same layouts, a paired test of every pair.

    mial eval rollout --task reach --bundle A --episodes 400 --seed 3000 --json > a.json
    mial eval rollout --task reach --bundle B --episodes 400 --seed 3000 --json > b.json
    python models/train/rollout_stats.py a.json b.json --paper 15/15

Per file: successes k / n with the Wilson score interval; the failures split into "another
instance" (the arm went for an instance other than the one the order names), "the named one,
not done" (with the median shortfall, mm) and "none engaged"; the layouts where another
instance lies within one feature-map row of the target (`rivals_within_a_row`), how often the
arm went for the named one there and succeeded; with `--near-x MM`, the layouts whose target
lies nearer the robot than MM (x, arm frame).

Paired (files sharing layout seeds): the episodes where one succeeded and the other failed,
and the exact two-sided McNemar p (binomial on those discordant episodes): on the same layouts
the draw of the layouts cancels, so this separates two networks far sooner than comparing
their two rates. `--paper K/N` also tests each file against a published count (Fisher's exact,
two-sided; the paper rolled out 15 reaches, 15 pushes and 20 picks, Section IV-B, so its
Table II is 15 / 15, 13 / 15 and 17 / 20 for the score map, 4 / 15, 2 / 15, 2 / 20 for FC).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from statistics import median


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of k successes in n (well behaved at 0 and n, unlike k/n ± ...)."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def binom_two_sided(k: int, n: int) -> float:
    """Exact two-sided p of k or more extreme out of n at p = 1/2 (McNemar's exact test)."""
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(0, min(k, n - k) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def fisher_two_sided(a: int, n1: int, b: int, n2: int) -> float:
    """Fisher's exact two-sided p for a / n1 against b / n2 (sum of tables no likelier than seen)."""
    total, succ = n1 + n2, a + b
    def prob(x: int) -> float:
        return math.comb(n1, x) * math.comb(n2, succ - x) / math.comb(total, succ)
    seen = prob(a)
    lo, hi = max(0, succ - n2), min(n1, succ)
    return min(1.0, sum(p for x in range(lo, hi + 1) if (p := prob(x)) <= seen * (1 + 1e-9)))


def describe(path: Path, d: dict, near_x: float | None, paper: tuple[int, int] | None) -> list[str]:
    out = d["outcomes"]
    n, k = len(out), sum(o["success"] for o in out)
    lo, hi = wilson(k, n)
    fails = [o for o in out if not o["success"]]
    other = [o for o in fails if o["engaged"] is not None and o["engaged"] != o["target"]]
    named = [o for o in fails if o["engaged"] == o["target"]]
    none = [o for o in fails if o["engaged"] is None]
    short = f", median shortfall {median(o['shortfall_mm'] for o in named):.1f} mm" if named else ""
    temp = d.get("temperature")
    mode = "greedy" if not temp else f"drawn at T = {temp:g}, sample seed {d.get('sample_seed')}"
    seeds = (out[0]["seed"], out[-1]["seed"]) if out else (None, None)
    lines = [
        f"{path.name}: {d['task']} {d['bundle']} ({mode}), layouts {seeds[0]}-{seeds[1]}",
        f"  success {k} / {n} = {100 * k / n:.1f} % (95 % interval {100 * lo:.1f} - {100 * hi:.1f} %); "
        f"deadline misses {d['misses']}, outside the box {d['outside_box']}",
        f"  failures: another instance {len(other)}, the named one not done {len(named)}{short}, "
        f"none engaged {len(none)}",
    ]
    rb = [o for o in out if o["rivals_within_a_row"] > 0]
    if rb:
        went = sum(o["engaged"] == o["target"] for o in rb)
        lines.append(f"  another instance within one map row: {len(rb)} layouts ({100 * len(rb) / n:.1f} %), "
                     f"went for the named one {went} ({100 * went / len(rb):.1f} %), "
                     f"done {sum(o['success'] for o in rb)}; elsewhere done "
                     f"{k - sum(o['success'] for o in rb)} / {n - len(rb)}")
    if near_x is not None:
        near = [o for o in out if o["layout"][o["target"]]["x"] < near_x]
        lines.append(f"  target nearer than x = {near_x:g} mm: {len(near)} layouts, done "
                     f"{sum(o['success'] for o in near)}")
    if paper is not None:
        pk, pn = paper
        lines.append(f"  against the paper's {pk} / {pn}: Fisher p = {fisher_two_sided(k, n, pk, pn):.2g}")
    return lines


def paired(a: tuple[Path, dict], b: tuple[Path, dict]) -> str | None:
    sa = {o["seed"]: o["success"] for o in a[1]["outcomes"]}
    sb = {o["seed"]: o["success"] for o in b[1]["outcomes"]}
    common = sorted(set(sa) & set(sb))
    if not common:
        return None
    only_a = sum(sa[s] and not sb[s] for s in common)
    only_b = sum(sb[s] and not sa[s] for s in common)
    ka, kb = sum(sa[s] for s in common), sum(sb[s] for s in common)
    p = binom_two_sided(only_a, only_a + only_b)
    return (f"{a[0].name} vs {b[0].name} on {len(common)} shared layouts: {ka} against {kb} done; "
            f"only the first {only_a}, only the second {only_b}, McNemar exact p = {p:.2g}")


def count(text: str) -> tuple[int, int]:
    k, _, n = text.partition("/")
    if not (k.isdigit() and n.isdigit() and 0 <= int(k) <= int(n) and int(n) > 0):
        raise argparse.ArgumentTypeError(f"expected K/N with 0 <= K <= N, N > 0, got {text!r}")
    return int(k), int(n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="+", type=Path, help="`mial eval rollout --json` outputs")
    ap.add_argument("--near-x", type=float, metavar="MM",
                    help="also count the layouts whose target lies nearer the robot than this x (mm)")
    ap.add_argument("--paper", type=count, metavar="K/N", help="test each file against this published count")
    a = ap.parse_args()
    runs = []
    for path in a.files:
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SystemExit(f"{path}: not a readable `mial eval rollout --json` file: {e}")
        if "outcomes" not in d:
            raise SystemExit(f"{path}: no `outcomes` field: not a `mial eval rollout --json` file")
        runs.append((path, d))
        print("\n".join(describe(path, d, a.near_x, a.paper)))
    for i in range(len(runs)):
        for j in range(i + 1, len(runs)):
            if line := paired(runs[i], runs[j]):
                print(line)


if __name__ == "__main__":
    main()

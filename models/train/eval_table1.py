"""Fill Table I from `mial eval localization` runs on several test seeds.

    python models/train/eval_table1.py [--n 4096] [--seeds 1000 1001 1002] > table1.md

Runs ./target/release/mial for every models/loc-METHOD-nN bundle and prints a markdown table
of mean ± standard deviation over the seeds beside the paper's numbers; the raw JSON lines
go to models/train/table1-eval.jsonl.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
from pathlib import Path

METHODS = [("fc", "FC layers", "55.71", "5.96"), ("conv", "Conv layers", "84.5", "13.04"),
           ("softmax", "Spatial softmax", "25.17", "23"), ("onehot", "+ one-hot position", "99.51", "71.31"),
           ("coord", "+ 2D coordinate map", "100", "91.5"), ("score", "+ raster score map (proposed)", "100", "99.39")]
SIZES = [4096, 32, 8]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1000, 1001, 1002])
    ap.add_argument("--mial", default="./target/release/mial")
    ap.add_argument("--only", nargs="*", help="bundle names to score (default: all loc-*)")
    a = ap.parse_args()
    path = Path("models/train/table1-eval.jsonl")
    # Runs already recorded (same bundle, seed and n) are reused, so the grid can be scored
    # while it trains; delete the file to score everything afresh.
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            r = json.loads(line)
            done[(r["bundle"], r["seed"], r["n"], r.get("apples"))] = r
    raw = path.open("a")
    cell = {}
    grid = [(m, n, Path(f"models/loc-{m}-n{n}")) for m, *_ in METHODS for n in SIZES]
    named = {b for *_, b in grid}
    variants = [(b.name, None, b) for b in sorted(Path("models").glob("loc-*")) if b not in named]
    for method, n, bundle in grid + variants:
        if not bundle.exists() or (a.only and bundle.name not in a.only):
            continue
        accs = []
        for seed in a.seeds:
            if (str(bundle), seed, a.n, None) in done:
                accs.append(100 * done[(str(bundle), seed, a.n, None)]["accuracy"])
                continue
            out = subprocess.run([a.mial, "eval", "localization", "--bundle", str(bundle), "--n", str(a.n),
                                  "--seed", str(seed), "--json"], check=True, capture_output=True, text=True)
            r = json.loads(out.stdout)
            raw.write(json.dumps(r) + "\n")
            raw.flush()
            accs.append(100 * r["accuracy"])
        sd = statistics.stdev(accs) if len(accs) > 1 else 0.0
        cell[(method, n)] = f"{statistics.mean(accs):.2f} ± {sd:.2f}"
    print("| method | paper N=4096 | mial N=4096 | paper N=32 | mial N=32 | mial N=8 |")
    print("|---|---|---|---|---|---|")
    for method, name, p4096, p32 in METHODS:
        get = lambda n: cell.get((method, n), "not run")
        print(f"| {name} | {p4096} % | {get(4096)} % | {p32} % | {get(32)} % | {get(8)} % |")
    print(f"\nmean ± sd of accuracy over test seeds {a.seeds}, {a.n} scenes each, `mial eval localization`.")
    rows = [(name, cell[(name, None)]) for name, _, b in variants if (name, None) in cell]
    if rows:
        print("\n| variant bundle | accuracy |\n|---|---|")
        for name, acc in rows:
            print(f"| {name} | {acc} % |")


if __name__ == "__main__":
    main()

"""Choose a recipe's seed by rollouts on validation layouts: fit it once per seed, roll each fit out
with mial on layouts the demonstrations and Table II do not use, and name the best.

    python models/train/select_seed.py --task pick-place \\
        --recipe recipes/il-paper-score-pick-place.toml --data DEMOS/pick-place \\
        --val DEMOS/pick-place-val --seeds 0 1 2 3 4 --out-dir OUT [--layouts 2000] [--episodes 40]

Run from the repository root, after `cargo build --release`. Each seed is trained with
`python -m mial_train.train_imitation --recipe R --data D --val V --seed S --out OUT/seed-S`
(in models/train, as the manifests record), then rolled out by `mial eval rollout --task T
--bundle OUT/seed-S --episodes N --seed LAYOUTS`, greedy and drawn at T = 1. The best seed has
the most drawn successes (Table II's figure), ties by greedy, then by the lower seed; a fit
that misses a deadline or moves outside the box is refused, since the rollout was not the
policy's (`--greedy ties`: greedy rolled out only for the fits tied on drawn successes;
`--vision-from NET`: every seed fitted on NET in place of the recipe's network). Prints a markdown table and the chosen seed; each rollout's JSON is kept beside its
bundle (OUT/seed-S/rollout-{greedy,drawn}.json). Put the chosen seed in the recipe to make the
committed bundle. Used for models/il-paper-pick-place-score (docs/experiments/table2.md, "How
much of Table II is the draw"). Keep --layouts clear of the layouts you report (Table II uses
1000-1039) and of the demonstrations' seeds: the choice is then a validation step, not a
look at the test set. Choosing by rollouts uses the simulator's success check, which the
demonstrations alone do not give; on a real arm it costs N trials a seed.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def fit(a: argparse.Namespace, seed: int) -> Path:
    out = (a.out_dir / f"seed-{seed}").resolve()
    cmd = [sys.executable, "-m", "mial_train.train_imitation", "--recipe", str(a.recipe), "--data",
           str(a.data.resolve()), "--val", str(a.val.resolve()), "--seed", str(seed), "--out", str(out)]
    if a.vision_from is not None:
        cmd += ["--vision-from", str(a.vision_from.resolve())]
    print(f"[seed {seed}] fitting: {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
    subprocess.run(cmd, cwd=ROOT / "models" / "train", check=True, stdout=subprocess.DEVNULL)
    return out


def rollout(a: argparse.Namespace, bundle: Path, drawn: bool) -> dict:
    cmd = [str(a.mial), "eval", "rollout", "--task", a.task, "--bundle", str(bundle), "--episodes",
           str(a.episodes), "--seed", str(a.layouts), "--json"] + (["--temperature", "1"] if drawn else [])
    report = json.loads(subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    (bundle / f"rollout-{'drawn' if drawn else 'greedy'}.json").write_text(json.dumps(report))
    return report


def clean(report: dict | None) -> bool:
    """A rollout the policy alone decided: no missed deadline, no move outside the box."""
    return report is None or (report["misses"] == 0 and report["outside_box"] == 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", required=True, choices=["reach", "push", "pick-place"])
    ap.add_argument("--recipe", type=Path, required=True, help="relative to models/train, as in the manifests")
    ap.add_argument("--data", type=Path, required=True, help="the demonstrations (mial record)")
    ap.add_argument("--val", type=Path, required=True, help="held-out demonstrations for the trainer's report")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--out-dir", type=Path, required=True, help="one bundle per seed: OUT/seed-S")
    ap.add_argument("--layouts", type=int, default=2000, help="first validation layout (default 2000)")
    ap.add_argument("--episodes", type=int, default=40, help="validation layouts per rollout (default 40)")
    ap.add_argument("--vision-from", type=Path, metavar="BUNDLE",
                    help="the network to fit each policy stage on, in place of the recipe's vision-from (a refitted "
                         "reach network, say)")
    ap.add_argument("--greedy", choices=["all", "ties"], default="all",
                    help="roll every fit out greedy too (all, the default), or only the fits tied on drawn successes, "
                         "the one place the rule reads greedy (ties: half the rollouts)")
    ap.add_argument("--mial", type=Path, default=ROOT / "target" / "release" / "mial")
    a = ap.parse_args()
    if not a.mial.exists():
        sys.exit(f"{a.mial}: not built (cargo build --release)")
    rows = []
    for seed in a.seeds:
        bundle = fit(a, seed)
        drawn = rollout(a, bundle, True)
        greedy = rollout(a, bundle, False) if a.greedy == "all" else None
        rows.append([seed, greedy, drawn, bundle])
        print(f"[seed {seed}] drawn {100 * drawn['success_rate']:.1f} %"
              + ("" if greedy is None else f", greedy {100 * greedy['success_rate']:.1f} %"), file=sys.stderr, flush=True)
    if a.greedy == "ties":
        ok = [r for r in rows if clean(r[2])]
        top = [r for r in ok if r[2]["success_rate"] == max((q[2]["success_rate"] for q in ok), default=-1)]
        for r in top if len(top) > 1 else []:
            r[1] = rollout(a, r[3], False)
    rows = [(seed, g, d, clean(g) and clean(d)) for seed, g, d, _ in rows]
    print(f"| seed | greedy (layouts {a.layouts}-{a.layouts + a.episodes - 1}) | drawn at T = 1 |\n|---|---|---|")
    for seed, g, d, fine in rows:
        gs = "–" if g is None else f"{100 * g['success_rate']:.1f} %"
        print(f"| {seed} | {gs} | {100 * d['success_rate']:.1f} %{'' if fine else ' (refused: deadline misses or moves outside the box)'} |")
    ok = [r for r in rows if r[3]]
    if not ok:
        sys.exit("no seed rolled out cleanly")
    best = max(ok, key=lambda r: (r[2]["success_rate"], -1 if r[1] is None else r[1]["success_rate"], -r[0]))
    print(f"\nchosen: seed {best[0]} ({a.out_dir / f'seed-{best[0]}'})")


if __name__ == "__main__":
    main()

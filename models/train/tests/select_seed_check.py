"""select_seed.py's rule, with its fits and rollouts replaced by planted results (no training, no mial):

    cd models/train && VENV/bin/python tests/select_seed_check.py

- the seed with the most drawn successes wins; a tie goes to the greedy figure, then the lower seed;
- `--greedy ties` rolls greedy out for the tied best fits only, `--greedy all` for every fit;
- a fit whose rollout missed a deadline or moved outside the box is refused even when best.

Exits non-zero naming the first mismatch.
"""
from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import select_seed  # noqa: E402


def run(drawn: dict, greedy: dict, mode: str, misses: dict | None = None) -> tuple[int, list]:
    """The seed select_seed.main chooses from planted rates, and the rollouts it asked for."""
    calls = []
    select_seed.fit = lambda a, seed: Path(f"planted/seed-{seed}")

    def rollout(a, bundle, is_drawn):
        seed = int(str(bundle).rsplit("-", 1)[1])
        calls.append((seed, "drawn" if is_drawn else "greedy"))
        rate = (drawn if is_drawn else greedy)[seed]
        return {"success_rate": rate, "misses": (misses or {}).get(seed, 0), "outside_box": 0}

    select_seed.rollout = rollout
    sys.argv = ["select_seed.py", "--task", "reach", "--recipe", "r.toml", "--data", "d", "--val", "v",
                "--seeds", *map(str, sorted(drawn)), "--out-dir", "out", "--greedy", mode, "--mial", sys.executable]
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        select_seed.main()
    chosen = int(out.getvalue().split("chosen: seed ")[1].split()[0])
    return chosen, calls


def main() -> int:
    drawn, greedy = {0: 0.80, 1: 0.85, 2: 0.85, 3: 0.70}, {0: 0.9, 1: 0.5, 2: 0.6, 3: 0.9}
    cases = [
        ("ties", None, 2, {(1, "greedy"), (2, "greedy")}),
        ("all", None, 2, {(s, "greedy") for s in drawn}),
        ("ties", {2: 1}, 1, set()),  # seed 2 refused: seed 1 alone at the top, no tie to break
    ]
    for mode, misses, want, want_greedy in cases:
        chosen, calls = run(drawn, greedy, mode, misses)
        got_greedy = {c for c in calls if c[1] == "greedy"}
        if chosen != want or got_greedy != want_greedy or {c for c in calls if c[1] == "drawn"} != {(s, "drawn") for s in drawn}:
            print(f"FAIL --greedy {mode}, misses {misses}: chose seed {chosen} (want {want}), greedy rollouts "
                  f"{sorted(got_greedy)} (want {sorted(want_greedy)})")
            return 1
    # Equal on both figures: the lower seed.
    chosen, _ = run({0: 0.5, 1: 0.9, 2: 0.9}, {0: 0.5, 1: 0.7, 2: 0.7}, "ties")
    if chosen != 1:
        print(f"FAIL a tie on drawn and greedy chose seed {chosen}, not the lower seed 1")
        return 1
    print("ok: most drawn successes, ties by greedy then the lower seed; greedy rolled out for ties only or all; "
          "a fit with a missed deadline refused")
    return 0


if __name__ == "__main__":
    sys.exit(main())

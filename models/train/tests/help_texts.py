"""Every trainer and analysis script answers `--help` with its text and exit status 0.

argparse formats each option's help with `%`, so a measured figure written as "73.5 % greedy"
in a help string is read as a format directive and `--help` crashes; this runs them all.

    cd models/train && VENV/bin/python tests/help_texts.py

Exits non-zero naming every script whose `--help` failed.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def is_cli(path: Path) -> bool:
    return 'if __name__ == "__main__":' in path.read_text()


def commands() -> list[list[str]]:
    """The command-line entry points: the files that run as a script (libraries are left out)."""
    mods = sorted(p.stem for p in (ROOT / "mial_train").glob("*.py") if is_cli(p))
    scripts = sorted(p.name for p in ROOT.glob("*.py") if is_cli(p))
    return [[sys.executable, "-m", f"mial_train.{m}"] for m in mods] + \
           [[sys.executable, s] for s in scripts]


def main() -> int:
    failed = []
    for cmd in commands():
        r = subprocess.run(cmd + ["--help"], cwd=ROOT, capture_output=True, text=True)
        name = cmd[-1]
        if r.returncode != 0 or len(r.stdout.strip()) < 40:
            failed.append(name)
            print(f"FAIL {name}: exit {r.returncode}: {r.stderr.strip().splitlines()[-1:] or r.stdout[:80]}")
        else:
            print(f"ok   {name}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

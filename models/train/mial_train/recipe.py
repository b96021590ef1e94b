"""Recipes: a trainer's settings in a TOML file (models/train/recipes/*.toml).

A recipe's keys are the trainer's long options without the dashes' prefix (`lr-loc = 0.05`
is `--lr-loc 0.05`); options given on the command line win over the recipe, and the recipe
wins over the trainer's defaults. An unknown key is an error naming the file and the key, so
a typo never trains silently with the default.
"""
from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


def parse(ap: argparse.ArgumentParser, argv, required: tuple[str, ...]) -> argparse.Namespace:
    """Parse argv over the defaults of `--recipe FILE`; `required` are the options (dest names)
    that the command line or the recipe must give."""
    ap.add_argument("--recipe", type=Path,
                    help="TOML file of option values (models/train/recipes/); flags given here override it")
    pre, _ = ap.parse_known_args(argv)
    if pre.recipe is not None:
        ap.set_defaults(**load(pre.recipe, ap))
    a = ap.parse_args(argv)
    missing = [d for d in required if getattr(a, d, None) is None]
    if missing:
        ap.error("missing " + ", ".join("--" + d.replace("_", "-") for d in missing) + " (on the command line or in the recipe)")
    return a


def load(path: Path, ap: argparse.ArgumentParser) -> dict:
    """The recipe's values keyed by argparse dest, each converted by its option's type."""
    if not path.is_file() and (RECIPES / path).is_file():
        path = RECIPES / path
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        sys.exit(f"{path}: {e}")
    actions = {a.dest: a for a in ap._actions if a.option_strings}
    out = {}
    for key, value in doc.items():
        dest = key.replace("-", "_")
        if dest in ("recipe", "help", "about") or dest not in actions:
            if key == "about":  # free text: what the recipe is for
                continue
            sys.exit(f"{path}: unknown key `{key}` (the trainer's options: "
                     + ", ".join(sorted(d.replace('_', '-') for d in actions if d not in ('help', 'recipe'))) + ")")
        act = actions[dest]
        if isinstance(value, list):  # an option taking several values (nargs): a TOML array
            if not isinstance(act.nargs, int) or len(value) != act.nargs:
                sys.exit(f"{path}: `{key}` takes {act.nargs or 1} value(s), the recipe gives {len(value)}")
            value = [act.type(v) for v in value] if act.type is not None else value
        elif act.type is not None and not isinstance(value, bool):
            value = act.type(value)
        if act.choices is not None and value not in act.choices:
            sys.exit(f"{path}: `{key}` = {value!r} is not one of {list(act.choices)}")
        out[dest] = value
    return out


def in_repository(path: Path | None) -> Path | None:
    """A path a recipe names: as given when it exists from here, else from the repository's top
    (recipes name committed bundles as models/NAME, whatever directory the trainer runs in)."""
    if path is None or path.exists() or path.is_absolute():
        return path
    top = Path(__file__).resolve().parents[3] / path
    return top if top.exists() else path


def relative(path: Path | None) -> str | None:
    """A path as the manifest records it: relative to the repository, never absolute."""
    if path is None:
        return None
    repo = Path(__file__).resolve().parents[3]
    try:
        return str(Path(path).resolve().relative_to(repo))
    except ValueError:
        return Path(path).name


def command(module: str, argv) -> str:
    """The manifest's `source.command`: the module and its arguments, with every absolute path
    made relative to the repository, or shown as DATA/NAME when it lies outside it (the data
    sets `mial synth` and `mial record` write), so no machine's paths are committed."""
    repo = Path(__file__).resolve().parents[3]
    out = []
    for arg in argv:
        prefix, sep, rest = arg.partition("lerobot:") if arg.startswith("lerobot:") else ("", "", arg)
        p = Path(rest)
        if p.is_absolute():
            try:
                rest = str(p.resolve().relative_to(repo))
            except ValueError:
                rest = "DATA/" + p.name
        out.append(prefix + sep + rest)
    return f"python -m {module} " + " ".join(out)


def require_files(directory: Path, names: tuple[str, ...], made_by: str) -> None:
    """Exit naming the directory and the first missing file, and what writes such a directory,
    instead of a traceback from deep inside numpy."""
    if not directory.is_dir():
        sys.exit(f"{directory}: no such directory (expected the output of {made_by})")
    for name in names:
        if not (directory / name).is_file():
            sys.exit(f"{directory}: no {name} (expected the output of {made_by})")

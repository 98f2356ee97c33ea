"""`tamp corpus --out DIR --count N --seed S`: write N seeded kitchen scenes (corpus_S.json ...).

Scene i has seed S + i, so any one scene can be drawn again alone. Exit codes: 0 written,
2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from services.corpus.generator import corpus_scene
from services.kernel.errors import InputError


class CorpusArgError(InputError):
    """A flag of `tamp corpus` is out of range."""


def write_corpus(out: Path, count: int, seed: int) -> list[Path]:
    """Write ``count`` scenes with seeds seed .. seed+count-1 into ``out``; the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(seed, seed + count):
        path = out / f"corpus_{k}.json"
        path.write_text(json.dumps(corpus_scene(k), indent=2) + "\n")
        paths.append(path)
    return paths


def run_corpus(args: argparse.Namespace) -> int:
    """The `tamp corpus` command; returns the exit code."""
    if args.count < 1:
        raise CorpusArgError(f"--count must be >= 1, got {args.count}")
    if args.seed < 0:
        raise CorpusArgError(f"--seed must be >= 0, got {args.seed}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CorpusArgError(f"--out {out}: exists and is not a folder")
    paths = write_corpus(out, args.count, args.seed)
    print(f"wrote {len(paths)} scenes to {out} (seeds {args.seed}..{args.seed + args.count - 1})")
    return 0


def register(subparsers: Any) -> None:
    """Add the `corpus` sub-command."""
    parser = subparsers.add_parser("corpus", help="write seeded kitchen scenes (the corpus benchmark's input)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, metavar="DIR", help="folder to write corpus_<seed>.json into")
    parser.add_argument("--count", type=int, default=200, help="how many scenes (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first scene (default 0)")
    parser.set_defaults(func=run_corpus)

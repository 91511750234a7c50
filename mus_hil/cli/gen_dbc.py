"""`mus-hil gen-dbc`: write the protocol DBC for a set of node ids."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mus_hil.protocol.definition import dbc_text


def register(subparsers) -> None:
    parser = subparsers.add_parser("gen-dbc", help="generate the protocol DBC for n nodes")
    parser.add_argument("--nodes", type=int, nargs="+", default=[1, 2], help="node ids (default 1 2)")
    parser.add_argument("--output", "-o", type=Path, default=None, help="file to write (default stdout)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    text = dbc_text(tuple(args.nodes))
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text)
    return 0

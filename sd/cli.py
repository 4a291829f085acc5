"""The `sd` command line, assembled: each subsystem registers its own subcommands (heavy
imports, torch and mujoco, happen inside the handlers so `sd --help` stays instant), and
`sd list tasks|methods|mask-models|profiles` prints sd.catalogue's valid names of each
closed set, whose help text every subcommand takes from there too."""
from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
import textwrap

from sd.catalogue import CATEGORIES, format_entries
from sd.errors import exit_code, unknown

# Modules that expose `register(sub, bench)`: `sub` is the top-level subparsers action,
# `bench` the subparsers of `sd bench`. A module that is absent is skipped.
_MODULES = ("sd.envs.cli", "sd.agent.cli", "sd.masks.cli", "analysis.status", "analysis.restore")


def _list(args) -> int:
    if args.category is None:
        for i, (category, entries) in enumerate(CATEGORIES.items()):
            print(("\n" if i else "") + f"# {category}")
            print(format_entries(entries()))
        return 0
    if args.category not in CATEGORIES:
        raise unknown("list category", args.category, CATEGORIES)
    print(format_entries(CATEGORIES[args.category]()))
    return 0


class _HelpFormatter(argparse.HelpFormatter):
    """Wraps option help at spaces only, so names like metaworld/door-open stay whole."""

    def _split_lines(self, text, width):
        return textwrap.wrap(re.sub(r"\s+", " ", text).strip(), width, break_on_hyphens=False)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose subparsers (created with its class) share _HelpFormatter."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sd", description="Segmentation Dreamer: environments, training, "
                     "mask models, benchmarks. `sd list` prints the valid tasks, methods, mask "
                     "models and study profiles; `sd COMMAND --help` the options of a command.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench_parser = sub.add_parser("bench", help="benchmarks (env speed, agent update speed)")
    bench = bench_parser.add_subparsers(dest="bench_command", metavar="WHAT")
    bench_parser.set_defaults(func=lambda args: bench_parser.print_help())
    lister = sub.add_parser("list", help=f"valid names, one a line with its description: "
                                         f"{' | '.join(CATEGORIES)}",
                            description="Print the valid names of a category, one a line with "
                                        "its description (all categories without one).")
    lister.add_argument("category", nargs="?", metavar="WHAT",
                        help=" | ".join(CATEGORIES) + " (default: all)")
    lister.set_defaults(func=_list)
    for name in _MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub, bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    from sd.runtime import configure_process

    configure_process()            # the measured process defaults (sd/runtime.py), before torch loads
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return exit_code("sd", lambda: args.func(args))
    except BrokenPipeError:
        # `sd list tasks | head`: the reader left; no traceback (and none at exit either).
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())

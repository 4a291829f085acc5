"""The `sd` command line. Each subsystem registers its own subcommands; heavy imports
(torch, mujoco) happen inside the handlers so `sd --help` stays instant."""
from __future__ import annotations

import argparse
import importlib
import sys

from sd.errors import UserError

# Modules that expose `register(sub, bench)`: `sub` is the top-level subparsers action,
# `bench` the subparsers of `sd bench`. A module that is absent is skipped.
_MODULES = ("sd.envs.cli", "sd.agent.cli", "sd.masks.cli")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sd", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench_parser = sub.add_parser("bench", help="benchmarks (env speed, agent update speed)")
    bench = bench_parser.add_subparsers(dest="bench_command", metavar="WHAT")
    bench_parser.set_defaults(func=lambda args: bench_parser.print_help())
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
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        result = args.func(args)
    except UserError as exc:
        print(f"sd: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sd: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())

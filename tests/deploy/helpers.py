"""Shared checks for the container and cluster files: the CLI's sub-commands and config files."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def subcommand_parsers() -> dict[str, argparse.ArgumentParser]:
    from deploy.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def train_config_of(command: str | list[str]):
    """The TrainConfig a `slamuzero train --config FILE KEY=VALUE...` command line would run."""
    from deploy.config import load_train_config

    args = check_slamuzero_command(command)
    return load_train_config(ROOT / args.config, args.overrides)


def check_slamuzero_command(command: str | list[str]) -> argparse.Namespace:
    """Parses a `slamuzero ...` command line with the real CLI parser and loads its config file."""
    argv = shlex.split(command) if isinstance(command, str) else list(command)
    assert argv[0] == "slamuzero", f"not a slamuzero command: {argv}"
    parsers = subcommand_parsers()
    assert argv[1] in parsers, f"slamuzero has no sub-command {argv[1]!r} (has {sorted(parsers)})"
    args = parsers[argv[1]].parse_args(argv[2:])
    config = getattr(args, "config", None)
    if config is not None:
        path = ROOT / config
        assert path.is_file(), f"{command}: config file {config} does not exist"
        from deploy.config import load_train_config

        overrides = [a for a in getattr(args, "overrides", []) or []]
        load_train_config(path, overrides)
    return args

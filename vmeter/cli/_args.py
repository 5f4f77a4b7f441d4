"""Argument types shared by the commands (argparse turns their errors into one usage line,
exit code 2)."""

from __future__ import annotations

import argparse


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (numpy's seed sequences take no negative one)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid seed {text!r}: an integer >= 0") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"invalid seed {v}: an integer >= 0")
    return v

"""
Values as the command line and the launch files spell them: one reading of each.

Each reader raises argparse.ArgumentTypeError with what was wrong, so that it serves as an
argparse `type` as it is (argparse prints the message); the launcher turns it into its own
error with where the value came from.
"""

import argparse
import math


def boolean(text):
    """Read true/false/1/0 (any case), as launch reads a boolean substitution."""
    value = str(text).strip().lower()
    if value not in ('true', 'false', '1', '0'):
        raise argparse.ArgumentTypeError(f'expected true or false, got {text!r}')
    return value in ('true', '1')


def positive(text):
    """Read a finite number > 0 (a speed factor, a rate)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f'must be a finite number > 0, got {text!r}')
    return value

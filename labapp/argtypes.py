"""argparse value types whose errors say what is allowed."""

from __future__ import annotations

import argparse
import math


def positive_int(text: str) -> int:
    """A whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: give a whole number >= 1")
    return value


def _number(text: str) -> float:
    """A finite number, or NaN (which fails every range check below)."""
    try:
        value = float(text)
    except ValueError:
        return math.nan
    return value if math.isfinite(value) else math.nan


def positive_float(text: str) -> float:
    """A finite number above 0 (a length, a rate, a duration, a frequency)."""
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: give a number > 0")
    return value


def adc_bits(text: str) -> int:
    """An ADC resolution, as acquisition.adc_bits allows: 1 to 24 bits."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 24:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: give a whole number of bits "
                                         "from 1 to 24")
    return value


def sound_speed(text: str) -> float:
    """A speed of sound in air, as environment.sound_speed_mps allows: 250 to 400 m/s."""
    value = _number(text)
    if not 250.0 <= value <= 400.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: give a speed of sound from "
                                         "250 to 400 m/s")
    return value


def absorption(text: str) -> float:
    """An energy absorption coefficient, as the room's walls allow: 0 <= alpha < 1."""
    value = _number(text)
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: give an absorption "
                                         "coefficient from 0 up to (not including) 1")
    return value

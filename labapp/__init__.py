"""labapp: lab application and signal library for hybrid RF/ultrasonic chirp ranging."""

__version__ = "0.1.0"

"""labapp: lab application and signal library for hybrid RF/ultrasonic chirp ranging."""

from importlib.metadata import PackageNotFoundError, version

try:  # pyproject.toml is the one place the number is written
    __version__ = version("labapp")
except PackageNotFoundError:  # a source tree that was never installed (pip install -e .)
    __version__ = "0+unknown"

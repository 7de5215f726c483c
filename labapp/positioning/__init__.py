"""Positions from ranges: robust multilateration and the geometry's dilution of precision."""

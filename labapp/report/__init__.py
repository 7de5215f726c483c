"""Figures and tables shared by every headless report (and the GUI's exports)."""

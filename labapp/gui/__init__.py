"""The PySide6 + pyqtgraph operator application; the only part of labapp that imports Qt."""

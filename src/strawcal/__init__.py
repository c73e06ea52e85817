"""strawcal: calibrate DEM contact parameters of straw-like bulk materials with LIGGGHTS.

The library is pure Python with I/O at its edges; the `strawcal` command (package
`strawcal_cli`) is a thin click layer over it.
"""

__version__ = "0.1.0"

"""helpers: the tested package behind the pose-estimation workbook.

One topic per module; ``geometry``, ``io`` and ``config`` are the shared core, and every other module imports
at most those three from this package, so any one module can be copied into a lab project on its own.
"""

__version__ = "0.1.0"

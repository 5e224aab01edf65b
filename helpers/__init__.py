"""helpers: the tested package behind the pose-estimation workbook, one folder per stage of the paper.

``core/`` (configuration, geometry, the camera type, file formats, Horn's method, ray casting, masks) is what
every stage shares. Each stage folder (``calibration``, ``labeling``, ``compositing``, ``networks``, ``pose``)
and the synthetic ``twin`` imports ``core`` and its own folder, never another stage, so ``core/`` plus one
stage folder can be copied into a lab project. ``viz``, ``exercises``, ``demo`` and the command line
(``python -m helpers``) orchestrate the stages; stages hand data to each other through files on disk. The
workbook's own data stays out of the stages: ``sample_clicks`` remakes the committed sample click files.
"""

__version__ = "0.1.0"

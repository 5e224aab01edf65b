"""What every stage shares: configuration, geometry (projection, transforms), file formats, Horn's method.

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""


"""What every stage shares: configuration, geometry (projection, transforms), file formats, Horn's method, ray
casting and object masks.

``config`` (quick mode, data folders), ``geometry`` (transforms, rotations, OpenCV's camera model),
``camera`` (the one ``Camera`` type and its calibration YAML), ``io`` (every file format: BOP scenes, images,
and, re-exported from ``object_files``, keypoints, clicks, models and meshes; ``files`` holds the atomic writes
and JSON checks they share), ``procrustes`` (Horn's absolute orientation), ``raycast`` (first-hit ray casting),
``masks`` (convex-hull masks and boxes).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

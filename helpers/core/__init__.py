"""What every stage shares: configuration, geometry (projection, transforms), file formats, Horn's method, ray
casting and object masks.

``config`` (quick mode, data folders), ``geometry`` (transforms, rotations, OpenCV's camera model),
``camera`` (the one ``Camera`` type and its calibration YAML), ``io`` (every file format: BOP scenes, the
object's keypoints, clicks, models and meshes, images; ``files`` holds the atomic writes and JSON checks they
share), ``procrustes`` (Horn's absolute orientation), ``raycast`` (first-hit ray casting), ``masks``
(convex-hull masks and boxes).

Imports nothing else of ``helpers``, so ``core/`` plus one stage folder can be copied into a lab project.
"""

"""First-hit ray casting against triangle meshes: embree (embreex) when installed, else trimesh's numpy caster.

Used for visibility: which model keypoints a camera sees, which pixels an object covers, which surface a ray of
the twin's renderer meets first. Units are whatever the meshes are in (metres in this workbook).
"""

from __future__ import annotations

import numpy as np
import trimesh

__all__ = ["RayCaster"]


def _triangles(mesh) -> np.ndarray:
    """Triangles (T, 3, 3) float64 of a trimesh.Trimesh or of a (T, 3, 3) array."""
    if isinstance(mesh, trimesh.Trimesh):
        return np.asarray(mesh.triangles, dtype=np.float64).reshape(-1, 3, 3)
    t = np.asarray(mesh, dtype=np.float64)
    if t.size and (t.ndim != 3 or t.shape[1:] != (3, 3)):
        raise ValueError(f"a mesh must be a trimesh.Trimesh or a (T, 3, 3) triangle array; got shape {t.shape}")
    return t.reshape(-1, 3, 3)


class RayCaster:
    """First-hit ray casting against a set of triangle meshes.

    ``meshes`` is a trimesh.Trimesh or a list of Trimesh and/or (T, 3, 3) triangle arrays; a hit reports the
    geometry (its index in the list) and the triangle of it. ``backend`` "auto" takes embree when embreex
    imports, "trimesh" forces trimesh's pure-numpy caster (slower, needs rtree). Attributes: ``backend`` (the
    caster in use) and ``tris`` (one (T_i, 3, 3) float64 array per geometry).
    """

    def __init__(self, meshes, backend: str = "auto"):
        if backend not in ("auto", "embree", "trimesh"):
            raise ValueError(f"backend must be 'auto', 'embree' or 'trimesh'; got {backend!r}")
        if isinstance(meshes, trimesh.Trimesh) or (isinstance(meshes, np.ndarray) and meshes.ndim == 3):
            meshes = [meshes]
        self.tris = [_triangles(m) for m in meshes]
        self.offsets = np.cumsum([0] + [len(t) for t in self.tris])
        self._embree = None
        if backend in ("auto", "embree"):
            try:
                from embreex import mesh_construction, rtcore_scene

                self._embree = rtcore_scene.EmbreeScene()
                for t in self.tris:
                    if len(t):
                        mesh_construction.TriangleMesh(self._embree, t.astype(np.float32))
                self._geom_ids = np.array([i for i, t in enumerate(self.tris) if len(t)], dtype=np.int64)
            except ImportError:
                if backend == "embree":
                    raise
        if self._embree is None:
            allt = np.concatenate(self.tris) if self.offsets[-1] else np.zeros((0, 3, 3))
            try:
                import rtree  # noqa: F401  (trimesh's fallback caster indexes triangles with it)
            except ImportError as e:
                raise ImportError("ray casting needs embreex (pip install embreex) or, for trimesh's slower "
                                  "fallback, rtree (pip install rtree)") from e
            from trimesh.ray.ray_triangle import RayMeshIntersector

            mesh = trimesh.Trimesh(allt.reshape(-1, 3), np.arange(len(allt) * 3).reshape(-1, 3), process=False)
            self._rmi = RayMeshIntersector(mesh) if len(allt) else None
        self.backend = "embree" if self._embree is not None else "trimesh"

    def _rays(self, origins, dirs) -> tuple[np.ndarray, np.ndarray]:
        # embree takes float32 rays: convert once, from whatever the caller has (float32 for the twin's renders)
        dtype = np.float32 if self._embree is not None else np.float64
        dirs = np.ascontiguousarray(dirs, dtype=dtype).reshape(-1, 3)
        origins = np.ascontiguousarray(np.broadcast_to(np.asarray(origins, dtype=dtype), dirs.shape))
        return origins, dirs

    def cast(self, origins, dirs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits of rays from ``origins`` (N, 3) (or one (3,) for all) along unit ``dirs`` (N, 3).

        Returns distance (N,) along the ray (inf on a miss), geometry index (N,) int (-1 on a miss) and
        triangle index within that geometry (N,) int (-1 on a miss).
        """
        origins, dirs = self._rays(origins, dirs)
        n = len(dirs)
        t = np.full(n, np.inf)
        geom = np.full(n, -1, dtype=np.int64)
        prim = np.full(n, -1, dtype=np.int64)
        if n == 0 or self.offsets[-1] == 0:
            return t, geom, prim
        if self._embree is not None:
            r = self._embree.run(origins, dirs, output=1)
            hit = r["geomID"] >= 0
            t[hit] = r["tfar"][hit]
            geom[hit] = self._geom_ids[r["geomID"][hit]]
            prim[hit] = r["primID"][hit]
            return t, geom, prim
        loc, idx_ray, idx_tri = self._rmi.intersects_location(origins, dirs, multiple_hits=False)
        t[idx_ray] = np.einsum("ij,ij->i", loc - origins[idx_ray], dirs[idx_ray])
        g = np.searchsorted(self.offsets, idx_tri, side="right") - 1
        geom[idx_ray] = g
        prim[idx_ray] = idx_tri - self.offsets[g]
        return t, geom, prim

    def first_hit(self, origins, dirs) -> np.ndarray:
        """Distance (N,) to the first hit along each ray, inf on a miss."""
        return self.cast(origins, dirs)[0]

    def occluded(self, origins, dirs) -> np.ndarray:
        """True (N,) where a ray hits anything."""
        origins, dirs = self._rays(origins, dirs)
        if len(dirs) == 0 or self.offsets[-1] == 0:
            return np.zeros(len(dirs), dtype=bool)
        if self._embree is not None:
            r = self._embree.run(origins, dirs, query="OCCLUDED")
            return np.asarray(r) >= 0
        return self._rmi.intersects_any(origins, dirs)

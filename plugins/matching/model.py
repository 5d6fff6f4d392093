"""Surface models for matching: a mesh (mm) prepared once for fast queries.

A :class:`SurfaceModel` holds, in the part's own frame (``{H}`` for a housing, ``{N}`` for a
horn, see ``earphone_plugins.parts.geometry``):

* an Open3D ``RaycastingScene`` of the mesh: exact closest points on the surface (fine ICP);
* a distance grid (voxel size ``grid_mm``) for cheap look-ups during the coarse yaw search;
* the surface visible from straight above (+z of the part frame), sampled on a regular grid:
  the points the score counts, their centroid (the coarse translation guess) and the
  footprint area (to tell which cluster is which part).

The part is assumed to rest with its frame's z axis along the support plane normal, which is
how the brace holds housings and the nest holds the horn.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from earphone_plugins.parts import TriMesh
from pipeline_core.errors import UserInputError

GRID_MARGIN_MM = 2.5


@dataclass
class SurfaceModel:
    """A part model ready for matching. All lengths in mm, all points in the part frame."""

    name: str
    mesh: TriMesh
    top_points_mm: np.ndarray  # (M, 3) surface seen from +z, on a regular xy grid
    top_spacing_mm: float
    footprint_area_mm2: float
    height_mm: float  # height of the visible surface above the part's support (base_z_mm)
    base_z_mm: float  # z (part frame) where the part rests on its support
    grid_origin_mm: np.ndarray
    grid_mm: float
    distance_grid_mm: np.ndarray  # (nx, ny, nz) float32 unsigned distance to the surface
    closest_grid_mm: np.ndarray  # (nx, ny, nz, 3) float32 closest surface point of each voxel centre
    normal_grid: np.ndarray  # (nx, ny, nz, 3) float32 face normal at that closest point
    edge_grid: np.ndarray  # (nx, ny, nz) bool: that closest point lies on an edge or vertex
    near_crease_grid: np.ndarray  # (nx, ny, nz) bool: voxel within CREASE_RADIUS_MM of a sharp edge
    _scene: object = field(default=None, repr=False)

    @property
    def top_centroid_mm(self) -> np.ndarray:
        return self.top_points_mm.mean(axis=0)

    @property
    def extent_mm(self) -> float:
        v = self.mesh.vertices_mm
        return float(np.linalg.norm(v.max(0) - v.min(0)))

    def raycasting_scene(self):
        if self._scene is None:
            self._scene = _raycasting_scene(self.mesh)
        return self._scene

    def closest(self, x_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points, their face normals and whether each lies on an edge/vertex
        (not inside its face), for (N, 3) points in the part frame."""
        import open3d as o3d

        x = o3d.core.Tensor(np.ascontiguousarray(x_mm, dtype=np.float32))  # type: ignore[call-overload]  # open3d's stub: dtype, device required
        res = self.raycasting_scene().compute_closest_points(x, nthreads=1)
        q, n = res["points"].numpy().astype(float), res["primitive_normals"].numpy().astype(float)
        return q, n, _on_edge(x_mm, q, n)

    def _voxel(self, x_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat index into the (raveled) grids of each point's nearest voxel (0 outside), and inside."""
        idx = np.rint((x_mm - self.grid_origin_mm) / self.grid_mm).astype(np.int64)
        nx, ny, nz = self.distance_grid_mm.shape
        i, j, k = idx[..., 0], idx[..., 1], idx[..., 2]
        # one unsigned comparison per axis: a negative index wraps to a huge one
        inside = (i.astype(np.uint64) < nx) & (j.astype(np.uint64) < ny) & (k.astype(np.uint64) < nz)
        flat = (i * ny + j) * nz + k
        return np.where(inside, flat, 0), inside

    def visible_from(self, dir_part: np.ndarray, eps_mm: float = 1e-3) -> np.ndarray:
        """Mask of the top samples not shadowed along ``dir_part`` (unit, part frame, towards the
        camera): the triangulation shadow. Cached per direction (rounded to 1e-3)."""
        import open3d as o3d

        key = tuple(np.round(dir_part, 3))
        cache = self.__dict__.setdefault("_vis_cache", {})
        if key not in cache:
            d = np.asarray(key, float) / np.linalg.norm(key)
            rays = np.hstack([self.top_points_mm + eps_mm * d, np.tile(d, (len(self.top_points_mm), 1))])
            rays_t = o3d.core.Tensor(rays.astype(np.float32))  # type: ignore[call-overload]  # open3d's stub: dtype, device required
            occ = self.raycasting_scene().test_occlusions(rays_t, nthreads=1)
            if len(cache) > 512:
                cache.clear()
            cache[key] = ~occ.numpy().astype(bool)
        return cache[key]

    def near_crease(self, x_mm: np.ndarray) -> np.ndarray:
        """True for points (part frame) within ``CREASE_RADIUS_MM`` of a sharp edge of the model:
        the points that fix the in-plane pose of a flat-topped part."""
        flat, inside = self._voxel(x_mm)
        return inside & self.near_crease_grid.reshape(-1)[flat]

    def grid_distance(self, x_mm: np.ndarray, cap_mm: float) -> np.ndarray:
        """Distance to the surface from the grid (nearest voxel), capped; outside the grid = cap."""
        flat, inside = self._voxel(x_mm)
        return np.where(inside, np.minimum(self.distance_grid_mm.reshape(-1)[flat], cap_mm), cap_mm)

    def grid_closest(self, x_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Approximate :meth:`closest` from the grid: the nearest voxel centre's closest point and
        face normal (exact signed distance on faces, within a voxel on edges). Points outside
        the grid get a far-away closest point (they fall out of every inlier radius)."""
        flat, inside = self._voxel(x_mm)
        q = self.closest_grid_mm.reshape(-1, 3)[flat].astype(float)
        q[~inside] = x_mm[~inside] + 1e3
        return q, self.normal_grid.reshape(-1, 3)[flat].astype(float), self.edge_grid.reshape(-1)[flat]


def _on_edge(x: np.ndarray, q: np.ndarray, n: np.ndarray, eps_mm: float = 1e-4) -> np.ndarray:
    """True where ``x - q`` is not along the face normal: the closest point is on an edge."""
    r = x - q
    dist = np.linalg.norm(r, axis=1)
    return (np.abs(np.einsum("ij,ij->i", n, r)) < 0.98 * dist) & (dist > eps_mm)


def sharp_edge_points(mesh: TriMesh, angle_deg: float = 30.0, step_mm: float = 0.1) -> np.ndarray:
    """Points every ``step_mm`` along the mesh edges whose two faces meet at more than ``angle_deg``
    (and along boundary edges)."""
    f = mesh.faces
    v = mesh.vertices_mm
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    # weld coincident vertices so faces of separate shells (e.g. the tab box) share edges
    _, vid = np.unique(np.round(v, 5), axis=0, return_inverse=True)
    vid = vid.ravel()
    e = np.sort(vid[np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])], axis=1)
    face = np.tile(np.arange(len(f)), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, face = e[order], face[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    sharp = []
    i = 0
    rep = {k: j for j, k in enumerate(vid)}  # welded id -> one original vertex
    while i < len(e):
        j = i
        while j + 1 < len(e) and same[j]:
            j += 1
        normals = n[face[i:j + 1]]
        if j == i or (normals @ normals[0]).min() < np.cos(np.deg2rad(angle_deg)):
            sharp.append((rep[e[i, 0]], rep[e[i, 1]]))
        i = j + 1
    pts = []
    for a, b in sharp:
        L = np.linalg.norm(v[b] - v[a])
        k = max(int(np.ceil(L / step_mm)), 1)
        t = np.linspace(0.0, 1.0, k + 1)[:, None]
        pts.append(v[a] + t * (v[b] - v[a]))
    return np.vstack(pts) if pts else np.zeros((0, 3))


CREASE_RADIUS_MM = 0.5


def _near_crease(mesh: TriMesh, grid_pts: np.ndarray, surface_dist_mm: np.ndarray) -> np.ndarray:
    """Voxels within CREASE_RADIUS_MM of a sharp edge (only those near the surface can be)."""
    from scipy.spatial import cKDTree

    out = np.zeros(len(grid_pts), bool)
    creases = sharp_edge_points(mesh)
    band = np.flatnonzero(surface_dist_mm < CREASE_RADIUS_MM)
    if len(creases) == 0 or len(band) == 0:
        return out
    d, _ = cKDTree(creases).query(grid_pts[band], k=1, distance_upper_bound=CREASE_RADIUS_MM)
    out[band] = np.isfinite(d)
    return out


def _raycasting_scene(mesh: TriMesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    vertices = o3d.core.Tensor(mesh.vertices_mm.astype(np.float32))  # type: ignore[call-overload]  # open3d's stub: dtype, device required
    faces = o3d.core.Tensor(mesh.faces.astype(np.uint32))  # type: ignore[call-overload]  # open3d's stub: dtype, device required
    scene.add_triangles(vertices, faces)
    return scene


def _without_degenerate_faces(mesh: TriMesh, min_area_mm2: float = 1e-9) -> TriMesh:
    """Drop zero-area triangles: their normals are undefined (NaN in Open3D's closest points)."""
    v = mesh.vertices_mm[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    return TriMesh(mesh.vertices_mm, mesh.faces[area > min_area_mm2])


def check_mesh(mesh: TriMesh, source: str) -> None:
    """Reject meshes that cannot be matched: no faces, zero area, non-finite vertices."""
    if len(mesh.faces) == 0 or len(mesh.vertices_mm) == 0:
        raise UserInputError(f"{source}: mesh has no triangles (no surface to match)")
    if not np.all(np.isfinite(mesh.vertices_mm)):
        raise UserInputError(f"{source}: mesh has non-finite vertex coordinates")
    if mesh.area_mm2() <= 1e-6:
        raise UserInputError(f"{source}: mesh has zero surface area (degenerate triangles only)")


def build_model(mesh: TriMesh, name: str, top_spacing_mm: float = 0.4, grid_mm: float = 0.25,
                base_z_mm: float | None = None) -> SurfaceModel:
    """Prepare ``mesh`` (mm, part frame) for matching; ~0.5-1 s, done once per model (cached).

    ``base_z_mm``: where the part rests on its support (default: the mesh's lowest z)."""
    import open3d as o3d

    check_mesh(mesh, name)
    mesh = _without_degenerate_faces(mesh)
    scene = _raycasting_scene(mesh)
    lo, hi = mesh.vertices_mm.min(0), mesh.vertices_mm.max(0)
    # orthographic view from above: one ray per grid cell, straight down
    xs = np.arange(lo[0] + top_spacing_mm / 2, hi[0], top_spacing_mm)
    ys = np.arange(lo[1] + top_spacing_mm / 2, hi[1], top_spacing_mm)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    n = gx.size
    rays = np.zeros((n, 6), np.float32)
    rays[:, 0], rays[:, 1], rays[:, 2] = gx.ravel(), gy.ravel(), hi[2] + 10.0
    rays[:, 5] = -1.0
    hit = scene.cast_rays(o3d.core.Tensor(rays), nthreads=1)  # type: ignore[call-overload]  # open3d's stub: dtype, device required
    t = hit["t_hit"].numpy()
    ok = np.isfinite(t)
    if ok.sum() < 10:
        raise UserInputError(f"{name}: the mesh shows (almost) no surface from above (+z); "
                             "is its frame z axis the part's up direction?")
    top = rays[ok, :3].astype(float)
    top[:, 2] -= t[ok]
    # distance grid for the coarse search
    g0 = lo - GRID_MARGIN_MM
    dims = np.ceil((hi - lo + 2 * GRID_MARGIN_MM) / grid_mm).astype(int) + 1
    axes = [g0[i] + grid_mm * np.arange(dims[i]) for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)
    cp = scene.compute_closest_points(o3d.core.Tensor(pts), nthreads=1)  # type: ignore[call-overload]  # open3d's stub: dtype, device required
    closest = cp["points"].numpy()
    dist = np.linalg.norm(closest - pts, axis=1).reshape(tuple(dims))
    model = SurfaceModel(
        name=name, mesh=mesh, top_points_mm=top, top_spacing_mm=top_spacing_mm,
        footprint_area_mm2=float(ok.sum() * top_spacing_mm**2),
        height_mm=float(top[:, 2].max() - (lo[2] if base_z_mm is None else base_z_mm)),
        base_z_mm=float(lo[2] if base_z_mm is None else base_z_mm),
        grid_origin_mm=g0, grid_mm=grid_mm, distance_grid_mm=dist.astype(np.float32),
        closest_grid_mm=closest.reshape(tuple(dims) + (3,)).astype(np.float32),
        normal_grid=cp["primitive_normals"].numpy().reshape(tuple(dims) + (3,)).astype(np.float32),
        edge_grid=_on_edge(pts, closest, cp["primitive_normals"].numpy()).reshape(tuple(dims)),
        near_crease_grid=_near_crease(mesh, pts, dist.ravel()).reshape(tuple(dims)),
    )
    model._scene = scene
    return model


def model_from_reference_scan(points_mm: np.ndarray, name: str = "reference", max_edge_mm: float = 0.6,
                              plane_clearance_mm: float = 0.3) -> tuple[SurfaceModel, np.ndarray]:
    """A model from a reference scan of one part on its support plane (points in any frame, mm).

    The support plane is found and removed, the remaining 2.5-D surface is triangulated over the
    plane (Delaunay, triangles with an edge longer than ``max_edge_mm`` dropped). The model frame
    is the plane frame with its origin under the part's centroid, z along the plane normal.
    Returns the model and ``T_input_model`` (4x4) so poses can be related to the reference scan.
    """
    from scipy.spatial import Delaunay

    from .scene import fit_support_plane

    pts = np.asarray(points_mm, float)
    T_in_P = fit_support_plane(pts, up=None, seed=0)
    P = (pts - T_in_P[:3, 3]) @ T_in_P[:3, :3]
    part = P[P[:, 2] > plane_clearance_mm]
    if len(part) < 50:
        raise UserInputError(f"{name}: reference scan has fewer than 50 points above its support plane")
    c = part[:, :2].mean(0)
    part[:, :2] -= c
    tri = Delaunay(part[:, :2])
    f = tri.simplices
    e = np.stack([np.linalg.norm(part[f[:, i]] - part[f[:, (i + 1) % 3]], axis=1) for i in range(3)], 1)
    f = f[e.max(1) <= max_edge_mm]
    mesh = TriMesh(part, f.astype(np.int64))
    T_P_model = np.eye(4)
    T_P_model[:2, 3] = c
    return build_model(mesh, name, base_z_mm=0.0), T_in_P @ T_P_model

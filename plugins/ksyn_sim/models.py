"""Triangle meshes of the parametric objects of `ksyn_runtime.objects` and of the table.

The object table describes every object as a union of coloured primitives (box, cylinder with its
axis along z or x, sphere, ellipsoid, cone) in the object's frame, whose origin sits on the table
plane below the object's centre. This module turns them into Open3D triangle meshes, one mesh per
primitive so that a ray caster can tell which part (and so which colour) a ray hit, placed in the
world (robot base) frame by a table-top pose `(x, y, yaw)`.

Example:

    meshes = object_part_meshes("lemon", x=0.5, y=0.0, yaw_rad=0.3, z0=0.0)
    table = table_mesh(size_m=(0.8, 1.2), center_m=(0.5, 0.0), top_z_m=0.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from ksyn_runtime.objects import ObjectModel
from ksyn_sim.shapes import Part, object_parts

#: Tessellation: segments around a cylinder/cone, sphere resolution (Open3D's meaning).
CYLINDER_RESOLUTION = 40
SPHERE_RESOLUTION = 16
#: Thickness of the table top slab below its surface, metres.
TABLE_THICKNESS_M = 0.04


@dataclass(frozen=True)
class PartMesh:
    """One primitive's triangles in the world frame, with the colour (linear RGB 0..1) it has."""

    vertices: np.ndarray      # float32, shape (n_vertices, 3), metres, world frame
    triangles: np.ndarray     # uint32, shape (n_triangles, 3)
    color: tuple[float, float, float]

    def to_open3d(self) -> o3d.geometry.TriangleMesh:
        """A legacy Open3D mesh painted in the part's colour (for viewing and export)."""
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(self.vertices.astype(np.float64)),
                                         o3d.utility.Vector3iVector(self.triangles.astype(np.int32)))
        mesh.paint_uniform_color(self.color)
        mesh.compute_vertex_normals()
        return mesh


def _primitive(part: Part) -> o3d.geometry.TriangleMesh:
    """The part's mesh centred on its own centre, axis as the object table says, object frame."""
    a, b, c = part.size
    if part.shape == "box":
        mesh = o3d.geometry.TriangleMesh.create_box(a, b, c)
        mesh.translate((-a / 2, -b / 2, -c / 2))
    elif part.shape == "cylinder":
        mesh = o3d.geometry.TriangleMesh.create_cylinder(radius=a, height=c, resolution=CYLINDER_RESOLUTION)
    elif part.shape == "cone":
        # Open3D's cone runs from its base at z = 0 to its tip at z = height: centre it.
        mesh = o3d.geometry.TriangleMesh.create_cone(radius=a, height=c, resolution=CYLINDER_RESOLUTION)
        mesh.translate((0.0, 0.0, -c / 2))
    elif part.shape in ("sphere", "ellipsoid"):
        mesh = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=SPHERE_RESOLUTION)
        mesh.vertices = o3d.utility.Vector3dVector(np.asarray(mesh.vertices) * np.array([a, b, c]))
    else:
        raise ValueError(f"unknown primitive shape {part.shape!r}; known: box, cylinder, cone, sphere, ellipsoid")
    if part.axis == "x" and part.shape in ("cylinder", "cone"):
        # lying down: the z axis turns onto +x (rotation of +90 degrees about y)
        mesh.rotate(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), center=(0.0, 0.0, 0.0))
    mesh.translate(part.offset_m)
    return mesh


def pose_matrix(x: float, y: float, yaw_rad: float, z0: float = 0.0) -> np.ndarray:
    """The 4×4 object-to-world transform of an object standing at (x, y) on a plane at height z0."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = (x, y, z0)
    return T


def object_part_meshes(obj: str | ObjectModel, x: float = 0.0, y: float = 0.0, yaw_rad: float = 0.0,
                       z0: float = 0.0) -> list[PartMesh]:
    """The object's primitives as world-frame meshes, standing at (x, y, z0) turned by `yaw_rad`."""
    name = obj if isinstance(obj, str) else obj.name
    T = pose_matrix(x, y, yaw_rad, z0)
    out = []
    for part in object_parts(name):
        mesh = _primitive(part)
        v = np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3]
        out.append(PartMesh(v.astype(np.float32), np.asarray(mesh.triangles).astype(np.uint32), part.color))
    return out


def object_mesh(obj: str | ObjectModel, x: float = 0.0, y: float = 0.0, yaw_rad: float = 0.0,
                z0: float = 0.0) -> o3d.geometry.TriangleMesh:
    """One coloured Open3D mesh of the whole object (the union of its parts), world frame."""
    mesh = o3d.geometry.TriangleMesh()
    for part in object_part_meshes(obj, x, y, yaw_rad, z0):
        mesh += part.to_open3d()
    return mesh


def table_mesh(size_m: tuple[float, float], center_m: tuple[float, float] = (0.0, 0.0), top_z_m: float = 0.0,
               color: tuple[float, float, float] = (0.55, 0.42, 0.30)) -> PartMesh:
    """The table top: a slab of `size_m` (x, y) whose upper surface is at `top_z_m`, world frame."""
    sx, sy = size_m
    mesh = o3d.geometry.TriangleMesh.create_box(sx, sy, TABLE_THICKNESS_M)
    mesh.translate((center_m[0] - sx / 2, center_m[1] - sy / 2, top_z_m - TABLE_THICKNESS_M))
    return PartMesh(np.asarray(mesh.vertices).astype(np.float32), np.asarray(mesh.triangles).astype(np.uint32),
                    tuple(float(c) for c in color))

"""The robot's collision geometry as triangle meshes, read with yourdfpy and trimesh (the one
module that uses them): what ``plan`` checks for collisions (:func:`collision_elements`, turned
into coal shapes by :mod:`pincal.body.collision`) and what ``simulate --draw-links`` draws, placed
by yourdfpy's kinematics. The report's view3d.html draws Pinocchio's own loading of the same
elements (trimesh's import alone would add 0.3 s to every fit); a test holds the two to the same
vertices.

``package://NAME/path`` resolves under each folder of :func:`pincal.body.collision.package_dirs`
(``--package-path``, ROS_PACKAGE_PATH, AMENT_PREFIX_PATH, example-robot-data); other paths
relative to the URDF's folder. Meshes keep their units with the URDF's ``scale``; boxes,
cylinders and spheres become trimesh's tessellated primitives.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class LinkMesh:
    """One collision element of a link."""

    name: str
    """``LINK_i``: the link's name and the element's index (Pinocchio's naming)."""
    link: str
    link_T_mesh: np.ndarray
    """The element's origin in its link's frame (4, 4) [m]."""
    vertices: np.ndarray
    """(V, 3) [m] in the element's frame."""
    triangles: np.ndarray
    """(T, 3) vertex indices."""
    primitive: tuple | None = None
    """The URDF's own shape where it is one, exact for collision checks: ("box", (x, y, z)),
    ("cylinder", radius, length) about z, ("sphere", radius) [m]; None for a mesh file."""


def _resolver(urdf: Path, dirs: list[str]):
    import yourdfpy

    missing: list[str] = []

    def handler(fname: str) -> str:
        if fname.startswith("package://"):
            rel = fname[len("package://"):]
            for d in dirs:
                p = Path(d) / rel
                if p.is_file():
                    return str(p)
            missing.append(fname)
            return fname
        out = yourdfpy.filename_handler_magic(fname, dir=str(urdf.parent))
        if not Path(out).is_file():
            missing.append(fname)
        return out

    return handler, missing


def _element_mesh(geometry, handler, missing: list):
    """(vertices, triangles, primitive) of one URDF geometry element, or None (no geometry)."""
    import trimesh

    primitive = None
    if geometry.box is not None:
        size = tuple(float(v) for v in geometry.box.size)
        m, primitive = trimesh.creation.box(extents=np.asarray(size)), ("box", size)
    elif geometry.cylinder is not None:
        r, L = float(geometry.cylinder.radius), float(geometry.cylinder.length)
        m = trimesh.creation.cylinder(radius=r, height=L, sections=24)
        primitive = ("cylinder", r, L)
    elif geometry.sphere is not None:
        r = float(geometry.sphere.radius)
        m, primitive = trimesh.creation.icosphere(subdivisions=2, radius=r), ("sphere", r)
    elif geometry.mesh is not None:
        path = handler(geometry.mesh.filename)
        if not Path(path).is_file():
            missing.append(geometry.mesh.filename)
            return None
        m = trimesh.load(path, force="mesh")
        if geometry.mesh.scale is not None:
            m.apply_scale(geometry.mesh.scale)
    else:
        return None
    if len(m.faces) == 0:
        return None
    return np.asarray(m.vertices, float), np.asarray(m.faces, int), primitive


def _load(urdf: str | Path, dirs: list[str]):
    """(yourdfpy's URDF with its kinematic scene graph, and every collision element with
    geometry as a :class:`LinkMesh`): yourdfpy parses the URDF, trimesh reads the mesh files and
    makes the primitives; a mesh file that cannot be found or read is bad input naming it."""
    import yourdfpy

    urdf = Path(urdf)
    handler, missing = _resolver(urdf, dirs)
    try:
        robot = yourdfpy.URDF.load(str(urdf), build_scene_graph=True,
                                   build_collision_scene_graph=False, load_meshes=False,
                                   load_collision_meshes=False, filename_handler=handler)
        out = []
        for link in robot.robot.links:
            for k, c in enumerate(link.collisions):
                mesh = _element_mesh(c.geometry, handler, missing)
                if mesh is None:
                    continue
                T = np.eye(4) if c.origin is None else np.asarray(c.origin, float)
                out.append(LinkMesh(f"{link.name}_{k}", link.name, T, *mesh))
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any parser or mesh reader failure is the file's
        raise InputError(f"{urdf}: its collision geometry cannot be read ({exc})",
                         culprit=str(urdf)) from None
    if missing:
        raise InputError(f"{urdf}: collision mesh {missing[0]} not found (package:// is "
                         f"looked up under {', '.join(dirs) or 'no folder'}; add one with "
                         "--package-path)", culprit=str(urdf))
    return robot, out


def collision_elements(urdf: str | Path, dirs: list[str]) -> list[LinkMesh]:
    """Every ``<collision>`` element of a URDF that has geometry, read with yourdfpy and trimesh
    (mesh files through ``package://`` under ``dirs``), each with its link and origin."""
    return _load(urdf, dirs)[1]


class RobotMeshes:
    """A URDF's collision meshes (:class:`LinkMesh`) placed at any joint values, each
    chain joint's origin corrected by a twist (origin . exp(x), as calibrated.urdf), by
    yourdfpy's forward kinematics, in the URDF's root link frame [m]."""

    def __init__(self, urdf: str | Path, dirs: list[str]):
        self._urdf, self.meshes = _load(urdf, dirs)
        self._joints = {j.name: j for j in self._urdf.robot.joints}
        self._origin = {n: (np.eye(4) if j.origin is None else np.array(j.origin, float))
                        for n, j in self._joints.items()}

    def at(self, joint_values: dict, corrections: dict | None = None) -> list:
        """[(name, vertices (V, 3) [m] in the root link's frame, triangles (T, 3))] at
        {joint: value} (other joints at zero), with {joint: twist (6,)} corrections."""
        from ..model.chain import exp6

        for name, x in (corrections or {}).items():
            self._joints[name].origin = self._origin[name] @ exp6(np.asarray(x, float))
        self._urdf.update_cfg({n: float(joint_values.get(n, 0.0))
                               for n in self._urdf.actuated_joint_names})
        out = []
        for m in self.meshes:
            T = self._urdf.get_transform(m.link) @ m.link_T_mesh
            out.append((m.name, m.vertices @ T[:3, :3].T + T[:3, 3], m.triangles))
        return out

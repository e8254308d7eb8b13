"""Poses that are safe to run: the robot's collision geometry against itself and the work cell,
and the camera's view of the board against the robot's links, on Pinocchio's GeometryModel
(coal). The only module that builds collision geometry.

* **Geometry**: the URDF's ``<collision>`` elements (meshes through ``package://`` resolved with
  :func:`package_dirs`), read with yourdfpy and trimesh
  (:func:`pincal.body.meshes.collision_elements`) and given to coal as its shapes: boxes, cylinders
  and spheres exact, meshes as bounding-volume hierarchies of their triangles, on the links' frames
  of Pinocchio's model; the board as a box (its printed
  area plus one square all round, 5 mm thick) where the calibration puts it (tool_T_board on the
  tool eye-to-hand, base_T_board in the world eye-in-hand).
* **Self-collision**: every pair of link geometries, less the pairs an SRDF disables (``--srdf``;
  without one, as MoveIt's setup assistant does: the pairs of links joined by a joint or on one
  joint, and the pairs already touching at the zero pose, the model's own overlaps), and the
  board against every link not rigidly fixed to it. A pair collides when coal finds contact.
* **Work cell** (capture.yaml ``workcell``: boxes and half-spaces in the root frame): every moving
  geometry (links on a chain joint's subtree, and the board on the tool) against every obstacle,
  with coal's security margin = ``clearance``: a pair closer than the clearance is a collision.
  Links fixed to the root (a base, a pedestal) are not checked against the cell.
* **Line of sight**: the pyramid from the camera's centre to the board's four outer corners (the
  rays to every corner lie inside it) against every link geometry that does not move with the
  board (those that do either always hide it or never: a property of the mount, not the pose).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..inputs.robots import example_robot_data_dir

BOARD_THICKNESS = 0.005
"""[m] The board's box, normal to its face."""


def package_dirs(extra=()) -> list[str]:
    """Folders ``package://NAME/...`` is resolved under (a folder holding NAME/): ``extra``
    (``--package-path``), ROS_PACKAGE_PATH's entries and their parents, AMENT_PREFIX_PATH's
    ``share`` folders, and the installed example-robot-data."""
    out = [str(Path(p)) for p in extra]
    for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if p:
            out += [p, str(Path(p).parent)]
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            out.append(str(Path(p) / "share"))
    try:
        out.append(str(example_robot_data_dir().parent.parent))
    except Exception:  # noqa: BLE001 - example-robot-data absent: nothing to add
        pass
    return list(dict.fromkeys(out))


@dataclass
class Check:
    """Why a pose is not runnable ('' when it is), by the first test it fails."""

    reason: str = ""
    detail: str = ""


@dataclass
class SafetyModel:
    """Collision geometry of a rig at the calibration (see the module's docstring)."""

    model: pin.Model
    geom: pin.GeometryModel
    chain_names: tuple
    """The chain joints, in chain order."""
    board_id: int | None
    obstacles: tuple
    obstacle_ids: list = field(default_factory=list)
    view_links: list = field(default_factory=list)
    """Geometry ids checked against the line of sight."""
    self_pairs: int = 0
    cell_pairs: int = 0
    data: object = None
    """Pinocchio's data and geometry data, reused by every check."""
    gdata: object = None

    @property
    def names(self) -> list[str]:
        return [g.name for g in self.geom.geometryObjects]


def _subtree_joints(model: pin.Model, root_joint: int) -> set[int]:
    out = {root_joint}
    for j in range(1, model.njoints):
        k = j
        while k > 0 and k not in out:
            k = model.parents[k]
        if k in out:
            out.add(j)
    return out


def coal_shape(element) -> coal.CollisionGeometry:
    """The coal shape of a :class:`pincal.body.meshes.LinkMesh`: its primitive where the URDF gives
    one (coal's cylinder, like the URDF's, lies along z about its centre), else a BVH of its
    triangles [m]."""
    if element.primitive is not None:
        kind, *dims = element.primitive
        if kind == "box":
            return coal.Box(*[float(v) for v in dims[0]])
        if kind == "cylinder":
            return coal.Cylinder(float(dims[0]), float(dims[1]))
        return coal.Sphere(float(dims[0]))
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(element.triangles), len(element.vertices))
    bvh.addVertices(np.ascontiguousarray(element.vertices, float))
    bvh.addTriangles(np.ascontiguousarray(element.triangles, dtype=np.int64))
    bvh.endModel()
    return bvh


def geometry_model(model: pin.Model, elements, urdf: str | Path = "") -> pin.GeometryModel:
    """A GeometryModel of collision elements (:class:`pincal.body.meshes.LinkMesh`, named
    ``LINK_k`` as Pinocchio names them), each on its link's body frame of ``model``."""
    geom = pin.GeometryModel()
    for e in elements:
        if not model.existBodyName(e.link):
            raise InputError(f"{urdf}: link '{e.link}' of a collision element is not in "
                             "the kinematic model", culprit=str(urdf))
        fid = model.getFrameId(e.link, pin.BODY)
        fr = model.frames[fid]
        placement = fr.placement * pin.SE3(np.asarray(e.link_T_mesh, float))
        geom.addGeometryObject(pin.GeometryObject(e.name, fr.parentJoint, fid, placement,
                                                  coal_shape(e)))
    return geom


def build(urdf: str | Path, chain_names, board_box: tuple | None, obstacles=(),
          clearance: float = 0.0, srdf: str | Path | None = None, extra_dirs=(),
          tool_frame: str | None = None, board_on_tool: bool = True) -> SafetyModel:
    """The safety model of a URDF. ``board_box`` = (placement 4x4 of the board's centre [m] in
    ``tool_frame`` (on the tool) or in the root frame, size (3,) [m]) or None."""
    from .meshes import collision_elements

    try:
        model = pin.buildModelFromUrdf(str(urdf))
    except (ValueError, RuntimeError, OSError) as exc:
        raise InputError(f"{urdf}: Pinocchio cannot read it ({exc})", culprit=str(urdf)) from None
    geom = geometry_model(model, collision_elements(urdf, package_dirs(extra_dirs)), urdf)
    n_links = len(geom.geometryObjects)
    board_id = None
    if board_box is not None:
        M, size = board_box
        if board_on_tool:
            fid = model.getFrameId(tool_frame)
            fr = model.frames[fid]
            joint, placement = fr.parentJoint, fr.placement * pin.SE3(np.asarray(M, float))
        else:
            joint, placement = 0, pin.SE3(np.asarray(M, float))
        obj = pin.GeometryObject("calibration_board", joint, placement,
                                 coal.Box(*[float(v) for v in size]))
        board_id = geom.addGeometryObject(obj)
    # self-collision pairs
    geom.addAllCollisionPairs()
    if srdf is not None:
        if not Path(srdf).is_file():
            raise InputError(f"{srdf}: no such SRDF", culprit=str(srdf))
        pin.removeCollisionPairs(model, geom, str(srdf))
    objs = geom.geometryObjects

    def adjacent(a: int, b: int) -> bool:
        ja, jb = objs[a].parentJoint, objs[b].parentJoint
        return ja == jb or model.parents[ja] == jb or model.parents[jb] == ja

    for cp in list(geom.collisionPairs):
        a, b = cp.first, cp.second
        if srdf is None and a < n_links and b < n_links and adjacent(a, b):
            geom.removeCollisionPair(cp)
        elif board_id in (a, b) and objs[a].parentJoint == objs[b].parentJoint:
            geom.removeCollisionPair(cp)  # the board and what it is bolted to
    if srdf is None:
        # as MoveIt's setup assistant does: pairs that touch at the zero pose are the model's
        # own overlaps (link geometry drawn through a joint), not collisions
        data, gdata = model.createData(), pin.GeometryData(geom)
        pin.computeCollisions(model, data, geom, gdata, pin.neutral(model), False)
        touching = [cp for p, cp in enumerate(geom.collisionPairs)
                    if gdata.collisionResults[p].isCollision()
                    and cp.first < n_links and cp.second < n_links]
        for cp in touching:
            geom.removeCollisionPair(cp)
    self_pairs = len(geom.collisionPairs)
    # the work cell: obstacles fixed to the universe, against every moving geometry
    moving = [k for k, o in enumerate(objs) if o.parentJoint != 0]
    ids = []
    for k, ob in enumerate(obstacles):
        if ob.box is not None:
            shape = coal.Box(*[float(v) for v in ob.box])
            place = pin.SE3(np.eye(3), np.asarray(ob.at, float))
        else:
            n = np.asarray(ob.plane[:3], float)
            d = float(ob.plane[3])
            nn = np.linalg.norm(n)
            # free space n.x >= -d: the obstacle is the half-space (-n).x <= d / |n|
            shape = coal.Halfspace(-n / nn, d / nn)
            place = pin.SE3.Identity()
        ids.append(geom.addGeometryObject(pin.GeometryObject(f"workcell_{k}", 0, place, shape)))
    for i in ids:
        for k in moving:
            geom.addCollisionPair(pin.CollisionPair(k, i))
    cell_pairs = len(geom.collisionPairs) - self_pairs
    for n in chain_names:
        if not model.existJointName(n):
            raise InputError(f"{urdf}: no joint '{n}' in its collision model", culprit=n)
    board_joint = objs[board_id].parentJoint if board_id is not None else None
    view = [k for k in range(n_links) if board_joint is None or objs[k].parentJoint != board_joint]
    sm = SafetyModel(model, geom, tuple(chain_names), board_id, tuple(obstacles), ids, view,
                     self_pairs, cell_pairs, model.createData(), pin.GeometryData(geom))
    for p, cp in enumerate(geom.collisionPairs):  # the clearance on the cell's pairs
        if cp.second in ids or cp.first in ids:
            sm.gdata.collisionRequests[p].security_margin = float(clearance)
    return sm


def _configuration(model: pin.Model, chain_names, q_chain: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration of chain joint values (continuous joints as cos, sin; every
    other joint neutral)."""
    q = pin.neutral(model)
    for name, v in zip(chain_names, q_chain, strict=True):
        j = model.joints[model.getJointId(name)]
        if j.nq == 2:
            q[j.idx_q], q[j.idx_q + 1] = np.cos(v), np.sin(v)
        else:
            q[j.idx_q] = v
    return q


def check_pose(sm: SafetyModel, q_chain: np.ndarray) -> Check:
    """Self-collision and the work cell at chain joint values (n,)."""
    q = _configuration(sm.model, sm.chain_names, np.asarray(q_chain, float))
    pin.computeCollisions(sm.model, sm.data, sm.geom, sm.gdata, q, False)
    objs = sm.geom.geometryObjects
    for p, cp in enumerate(sm.geom.collisionPairs):
        if sm.gdata.collisionResults[p].isCollision():
            a, b = objs[cp.first].name, objs[cp.second].name
            if cp.second in sm.obstacle_ids or cp.first in sm.obstacle_ids:
                k = sm.obstacle_ids.index(cp.second if cp.second in sm.obstacle_ids
                                          else cp.first)
                return Check("work cell", f"{a} within the clearance of "
                                          f"{sm.obstacles[k].describe()}")
            return Check("self-collision", f"{a} touches {b}")
    return Check()


def line_of_sight(sm: SafetyModel, q_chain: np.ndarray, root_T_camera: np.ndarray,
                  corners_root: np.ndarray) -> str:
    """'' when no link cuts the pyramid from the camera's centre to the board's outer corners
    (4, 3) [m, root frame], else the first link that does. Call after :func:`check_pose` at the
    same joint values (the geometry placements are reused)."""
    c = np.asarray(root_T_camera, float)[:3, 3]
    # stop 2 mm short of the board so that its own surface is not counted
    ends = [c + (p - c) * (1.0 - 0.002 / max(np.linalg.norm(p - c), 1e-9)) for p in corners_root]
    hull = coal.Convex.convexHull([c] + [np.asarray(e, float) for e in ends], False, None)
    eye = coal.Transform3s()
    req = coal.CollisionRequest()
    for k in sm.view_links:
        M = sm.gdata.oMg[k]
        res = coal.CollisionResult()
        if coal.collide(hull, eye, sm.geom.geometryObjects[k].geometry,
                        coal.Transform3s(M.rotation, M.translation), req, res):
            return sm.geom.geometryObjects[k].name
    return ""


def _shape_mesh(geo) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices (V, 3), triangles (T, 3)) of a coal shape in its own frame: a mesh as loaded,
    primitives tessellated (cylinders and capsules about z, boxes, spheres); None for others."""
    name = type(geo).__name__
    if name.startswith("BVHModel"):
        V = np.array(geo.vertices(), dtype=float)  # all at once: coal hands them as one array
        F = np.array([[t[0], t[1], t[2]] for t in (geo.tri_indices(i)
                                                   for i in range(geo.num_tris))], dtype=int)
        return V, F
    k = 24
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    if name in ("Cylinder", "Capsule"):
        r, h = float(geo.radius), float(geo.halfLength)
        ring = np.column_stack([r * np.cos(a), r * np.sin(a)])
        V = np.vstack([np.column_stack([ring, np.full(k, -h)]),
                       np.column_stack([ring, np.full(k, h)]), [[0, 0, -h], [0, 0, h]]])
        F = []
        for i in range(k):
            j = (i + 1) % k
            F += [[i, j, k + i], [j, k + j, k + i], [2 * k, j, i], [2 * k + 1, k + i, k + j]]
        return V, np.array(F)
    if name == "Box":
        hx, hy, hz = np.asarray(geo.halfSide, float)
        V = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
        F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        return V, F
    if name == "Sphere":
        r = float(geo.radius)
        lat = np.linspace(0, np.pi, 9)[1:-1]
        V = [[0, 0, r], [0, 0, -r]] + [[r * np.sin(t) * np.cos(p), r * np.sin(t) * np.sin(p),
                                        r * np.cos(t)] for t in lat for p in a]
        F = []
        for i in range(k):
            j = (i + 1) % k
            F += [[0, 2 + i, 2 + j], [1, 2 + (len(lat) - 1) * k + j, 2 + (len(lat) - 1) * k + i]]
            for b in range(len(lat) - 1):
                p0, p1 = 2 + b * k, 2 + (b + 1) * k
                F += [[p0 + i, p1 + i, p1 + j], [p0 + i, p1 + j, p0 + j]]
        return np.array(V), np.array(F)
    return None


class LinkGeometry:
    """A URDF's collision geometry as triangle meshes (loaded once), placed at any pose of the
    chain with any correction of its joint placements (origin . exp(x), as calibrated.urdf)."""

    def __init__(self, urdf: str | Path, chain_names, extra_dirs=()):
        try:
            self.model, self.geom = pin.buildModelsFromUrdf(
                str(urdf), package_dirs(extra_dirs),
                geometry_types=[pin.GeometryType.COLLISION])[:2]
        except (ValueError, RuntimeError, OSError) as exc:
            raise InputError(f"{urdf}: its collision geometry cannot be loaded ({exc})",
                             culprit=str(urdf)) from None
        self.chain_names = list(chain_names)
        meshes = [(k, g.name, _shape_mesh(g.geometry))
                  for k, g in enumerate(self.geom.geometryObjects)]
        self.meshes = [m for m in meshes if m[2] is not None]  # (a mesh's scale applied)
        objs = self.geom.geometryObjects
        self.parent_joint = [int(objs[k].parentJoint) for k, _, _ in self.meshes]
        """Pinocchio's joint id that each mesh (in the order of :meth:`at`) moves with."""
        self._nominal = [pin.SE3(self.model.jointPlacements[self.model.getJointId(n)])
                         for n in self.chain_names]

    def moving_with(self, joint_name: str) -> list[bool]:
        """Per mesh (in the order of :meth:`at`): does it move with ``joint_name`` (on a link
        after it, however many joints lie between)?"""
        jid = self.model.getJointId(joint_name)
        return [jid in list(self.model.supports[j]) for j in self.parent_joint]

    def at(self, q_chain: np.ndarray, corrections: np.ndarray | None = None) -> list:
        """[(link geometry name, vertices (V, 3) [m] in the root frame, triangles (T, 3))] at
        chain joint values (n,), each chain joint's placement corrected by its twist
        (``corrections`` (n, 6), default none)."""
        corr = (np.zeros((len(self.chain_names), 6)) if corrections is None
                else np.asarray(corrections, float))
        for name, x, M0 in zip(self.chain_names, corr, self._nominal, strict=True):
            self.model.jointPlacements[self.model.getJointId(name)] = M0 * pin.exp6(x)
        q = _configuration(self.model, self.chain_names, q_chain)
        data, gdata = self.model.createData(), pin.GeometryData(self.geom)
        pin.updateGeometryPlacements(self.model, data, self.geom, gdata, q)
        out = []
        for k, name, (V, F) in self.meshes:
            M = gdata.oMg[k]
            out.append((name, V @ np.asarray(M.rotation).T + np.asarray(M.translation), F))
        return out


_LOADED: dict = {}
_KEEP = 2


def _loaded(urdf: str | Path, chain_names, extra_dirs=()) -> LinkGeometry:
    """The :class:`LinkGeometry` of a URDF, loaded once per process for the same file (its
    path and its bytes), chain and package folders: a humanoid's 36 collision
    meshes take about a second to load, and ``watch`` draws the view after every fit.
    :meth:`LinkGeometry.at` sets every chain joint's placement anew on each call, so one
    object serves them all."""
    import hashlib

    try:
        p = Path(urdf).resolve()
        digest = hashlib.sha1(p.read_bytes()).hexdigest()
    except (OSError, ValueError):  # not a file that can be read: loaded as it comes
        return LinkGeometry(urdf, chain_names, extra_dirs)
    key = (str(p), digest, tuple(chain_names), tuple(package_dirs(extra_dirs)))
    geo = _LOADED.get(key)
    if geo is None:
        geo = LinkGeometry(urdf, chain_names, extra_dirs)
        if len(_LOADED) >= _KEEP:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = geo
    return geo


def link_meshes(urdf: str | Path, chain_names, corrections: np.ndarray,
                q_chain: np.ndarray, extra_dirs=()) -> list:
    """[(link geometry name, vertices (V, 3) [m] in the root frame, triangles (T, 3))] of the
    URDF's collision geometry at chain joint values (n,), with each chain joint's placement
    corrected by its twist (``corrections`` (n, 6), origin . exp(x) as calibrated.urdf): the
    robot's body for the 3-D view. ``corrections`` (k, n, 6): a list of k such answers, the
    URDF and its meshes loaded once."""
    corrections = np.asarray(corrections, float)
    geo = _loaded(urdf, chain_names, extra_dirs)
    if corrections.ndim == 3:
        return [geo.at(q_chain, c) for c in corrections]
    return geo.at(q_chain, corrections)

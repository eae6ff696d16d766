"""The robot in 3D: MuJoCo geoms as Rerun primitives and body poses from the joint positions.

Each body's geoms are logged once (static, in the body frame) under ``world/robot/<body>``
(``world/scene`` for the world body's floor and tables); the moving bodies' poses are then
recomputed by forward kinematics from the sampled joint positions, so the arm moves through
its cycle. ``world/obstacle`` shows the workspace obstacle while a contact obstruction lasts.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from scara_gym.recording.entities import OBSTACLE, ROBOT, SCENE
from scara_gym.recording.series import SeriesRows

_MUJOCO_GEOMS = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "boxes",
    int(mujoco.mjtGeom.mjGEOM_PLANE): "boxes",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinders",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsules",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "ellipsoids",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoids",
}
PLANE_HALF_THICKNESS_M = 0.002  # a plane drawn as a thin box
PLANE_DEFAULT_HALF_SIZE_M = 1.0  # for a plane MuJoCo makes infinite (size 0)


def xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo's (w, x, y, z) quaternions as Rerun's (x, y, z, w)."""
    return np.asarray(quat_wxyz)[..., [1, 2, 3, 0]]


def primitives(rr: Any, model: mujoco.MjModel, geoms: list[int]) -> dict[str, Any]:
    """Rerun archetypes for MuJoCo geoms, grouped by kind, in their body's frame."""
    groups: dict[str, dict[str, list]] = {}
    for g in geoms:
        kind = _MUJOCO_GEOMS.get(int(model.geom_type[g]))
        if kind is None:  # meshes and height fields are not drawn
            continue
        size, pos, quat = model.geom_size[g], model.geom_pos[g], model.geom_quat[g]
        matid = model.geom_matid[g]
        rgba = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]
        entry = groups.setdefault(kind, {"a": [], "b": [], "pos": [], "quat": [], "rgba": []})
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            half = [
                size[0] or PLANE_DEFAULT_HALF_SIZE_M,
                size[1] or PLANE_DEFAULT_HALF_SIZE_M,
                PLANE_HALF_THICKNESS_M,
            ]
            entry["a"].append(half)
            pos = pos - np.array([0.0, 0.0, half[2]])
        elif kind == "boxes":
            entry["a"].append(size.copy())
        elif kind == "ellipsoids":
            sphere = model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
            entry["a"].append([size[0]] * 3 if sphere else size.copy())
        else:  # cylinders and capsules: radius, half-length along the local z axis
            entry["a"].append(2.0 * size[1])
            entry["b"].append(size[0])
            if kind == "capsules":  # Rerun's capsules start at their first end
                axis = np.zeros(3)
                mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, size[1]]), quat)
                pos = pos - axis
        entry["pos"].append(np.array(pos))
        entry["quat"].append(xyzw(quat))
        entry["rgba"].append(np.round(np.clip(rgba, 0, 1) * 255).astype(np.uint8))
    out = {}
    for kind, e in groups.items():
        common = {"quaternions": e["quat"], "colors": e["rgba"]}
        if kind == "boxes":
            out[kind] = rr.Boxes3D(half_sizes=e["a"], centers=e["pos"], fill_mode="solid", **common)
        elif kind == "ellipsoids":
            out[kind] = rr.Ellipsoids3D(
                half_sizes=e["a"], centers=e["pos"], fill_mode="solid", **common
            )
        elif kind == "cylinders":
            out[kind] = rr.Cylinders3D(
                lengths=e["a"], radii=e["b"], centers=e["pos"], fill_mode="solid", **common
            )
        else:
            out[kind] = rr.Capsules3D(lengths=e["a"], radii=e["b"], translations=e["pos"], **common)
    return out


class RobotGeometry:
    """The bodies of a MuJoCo model as Rerun entities, and their poses at given joint positions.

    ``pose_stride``: one pose is logged every ``pose_stride`` joint-position samples.
    """

    def __init__(self, model: mujoco.MjModel, pose_stride: int) -> None:
        self._model = model
        self._stride = pose_stride
        self._kin = mujoco.MjData(model)  # its own data: the simulation's is left alone
        self._moving = [
            b
            for b in range(1, model.nbody)
            if model.body_mocapid[b] < 0 and model.body_weldid[b] != 0
        ]
        self._entities = [f"{ROBOT}/{model.body(b).name}" for b in self._moving]
        self._obstacle_geoms = [
            g for g in range(model.ngeom) if model.body_mocapid[model.geom_bodyid[g]] >= 0
        ]

    def log_static(self, rec: Any, rr: Any, rows: SeriesRows) -> None:
        """The geoms of every body as primitives, static, in the body's frame; opens the pose rows."""
        model = self._model
        for b in range(model.nbody):
            if model.body_mocapid[b] >= 0:
                continue
            geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b]
            if not geoms:
                continue
            if b == 0:
                entity = SCENE
            else:
                entity = f"{ROBOT}/{model.body(b).name}"
                if b not in self._moving:  # welded to the world: one static pose
                    xpos, xquat = self._pose(None)
                    rec.log(
                        entity,
                        rr.Transform3D(translation=xpos[b], quaternion=xyzw(xquat[b])),
                        static=True,
                    )
                else:
                    rows.open_poses(entity)
            for kind, archetype in primitives(rr, model, geoms).items():
                rec.log(f"{entity}/{kind}", archetype, static=True)

    def add_poses(self, rows: SeriesRows, times_ns: np.ndarray, step: int, q: np.ndarray) -> None:
        """The moving bodies' poses at every ``pose_stride``-th sample of joint positions ``q``."""
        picks = np.arange(self._stride - 1, q.shape[0], self._stride)
        bodies = self._moving
        pos = np.empty((picks.size, len(bodies), 3))
        quat = np.empty((picks.size, len(bodies), 4))
        for i, s in enumerate(picks):
            xpos, xquat = self._pose(q[s])
            pos[i], quat[i] = xpos[bodies], xquat[bodies]
        for b_i, entity in enumerate(self._entities):
            rows[entity].add(times_ns[picks], step, pos[:, b_i], xyzw(quat[:, b_i]))

    def log_obstacle(self, rec: Any, rr: Any, data: mujoco.MjData, show: bool) -> None:
        """Draw the workspace obstacle where the simulation (``data``) placed it, or clear it."""
        model = self._model
        if show and self._obstacle_geoms:
            g = self._obstacle_geoms[0]
            mocap = model.body_mocapid[model.geom_bodyid[g]]
            rec.log(
                OBSTACLE,
                rr.Transform3D(
                    translation=data.mocap_pos[mocap], quaternion=xyzw(data.mocap_quat[mocap])
                ),
            )
            for kind, archetype in primitives(rr, model, self._obstacle_geoms).items():
                rec.log(f"{OBSTACLE}/{kind}", archetype)
        else:
            rec.log(OBSTACLE, rr.Clear(recursive=True))

    def _pose(self, q: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """World positions and (w, x, y, z) orientations of all bodies at joint positions ``q``."""
        if q is not None:
            self._kin.qpos[: q.size] = q
        mujoco.mj_kinematics(self._model, self._kin)
        return self._kin.xpos, self._kin.xquat

"""Build a grasping scene: robot on a pedestal, table, obstacles, objects, fixed depth camera.

The scene is one MuJoCo model. `build_scene` places objects at seeded random positions and
yaws inside the placement region, lets them settle, and records the ids fpte needs later
(robot joints and actuators, table / obstacle / object geoms, contact sensors).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from fpte.errors import SceneError
from fpte.robot.lbr4_allegro import FINGERS
from fpte.robot.robot_model import RobotModel
from fpte.robot.rotations import mj_matrix_quat, quat_from_axis_angle, quat_wxyz_to_matrix
from fpte.scene.objects import ObjectSpec, get_object
from fpte.scene.scene_config import CameraConfig, SceneConfig

CAMERA_NAME = "depth_cam"
TABLE_PRIORITY = 2  # contact priorities: table over objects over the robot (docs/physics.md)
OBJECT_PRIORITY = 1
TABLE_BODY = "table"
OBSTACLE_BODY = "obstacles"


def object_body(i: int) -> str:
    return f"obj{i}"


@dataclass(frozen=True, eq=False)
class Scene:
    """A compiled scene and the indices into it. Object i is body ``obj{i}``."""

    config: SceneConfig
    robot: RobotModel
    model: mujoco.MjModel
    objects: tuple[ObjectSpec, ...]
    T_world_base: np.ndarray  # [4, 4]
    qpos_init: np.ndarray  # [nq] settled state with the robot at q_start
    robot_qadr: np.ndarray  # [J] qpos address of each robot joint
    robot_dofadr: np.ndarray  # [J]
    robot_actuators: np.ndarray  # [J] actuator index of each robot joint
    object_qadr: np.ndarray  # [n_obj] qpos address of each object's free joint
    object_body_ids: np.ndarray  # [n_obj]
    robot_geoms: np.ndarray
    hand_geoms: np.ndarray
    table_geoms: np.ndarray
    obstacle_geoms: np.ndarray
    object_geoms: tuple[np.ndarray, ...]
    sensor_adr: Mapping[str, int]  # contact sensor name -> sensordata address (found, [dist])
    # per object, after the settle and the rest check: tilt since placed (deg), xy drift (m),
    # speed (m/s, angular speed counted at 0.1 m); and how many placements were redrawn
    rest_tilt_deg: tuple[float, ...] = ()
    rest_drift: tuple[float, ...] = ()
    rest_speed: tuple[float, ...] = ()
    placement_redraws: int = 0
    # the robot's start posture [J]: the config's robot_start, or the one chosen for the table
    # and obstacles (`fpte.scene.start_posture`; q_home where it clears them)
    q_start: np.ndarray | None = None

    @property
    def start(self) -> np.ndarray:
        """The robot's start posture [J] (``q_start``, or q_home for a scene built without)."""
        return self.robot.q_home.copy() if self.q_start is None else self.q_start.copy()

    @property
    def n_objects(self) -> int:
        return len(self.objects)

    @property
    def table_top_z(self) -> float:
        return self.config.table.height

    def new_data(self) -> mujoco.MjData:
        """An MjData at the settled initial state."""
        d = mujoco.MjData(self.model)
        d.qpos[:] = self.qpos_init
        self.set_robot_ctrl(d, self.start)
        mujoco.mj_forward(self.model, d)
        return d

    def set_robot_q(self, d: mujoco.MjData, q: np.ndarray) -> None:
        d.qpos[self.robot_qadr] = q
        d.qvel[self.robot_dofadr] = 0.0

    def set_robot_ctrl(self, d: mujoco.MjData, q: np.ndarray) -> None:
        d.ctrl[self.robot_actuators] = q

    def robot_q(self, d: mujoco.MjData) -> np.ndarray:
        return d.qpos[self.robot_qadr].copy()

    def object_pose(self, d: mujoco.MjData, i: int = 0) -> np.ndarray:
        """T_world_object [4, 4] of object i's body frame."""
        T = np.eye(4)
        T[:3, 3] = d.xpos[self.object_body_ids[i]]
        T[:3, :3] = d.xmat[self.object_body_ids[i]].reshape(3, 3)
        return T


def _look_at_quat(pos: np.ndarray, lookat: np.ndarray) -> np.ndarray:
    """MuJoCo cameras look along their -z with +y up: build that frame, return wxyz."""
    fwd = lookat - pos
    fwd = fwd / np.linalg.norm(fwd)
    z = -fwd
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return mj_matrix_quat(np.stack([x, y, z], axis=1))


def _add_contact_sensor(spec: mujoco.MjSpec, name: str, subtree: str, body: str, with_dist: bool) -> None:
    # intprm = [data bits (1 = found, 8 = dist), reduce (1 = mindist), num]
    spec.add_sensor(
        name=name,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_XBODY,
        objname=subtree,
        reftype=mujoco.mjtObj.mjOBJ_BODY,
        refname=body,
        intprm=[9 if with_dist else 1, 1, 1],
    )


def _sample_xy(cfg: SceneConfig, radius: float, rng: np.random.Generator) -> tuple[float, float]:
    p = cfg.placement
    return float(rng.uniform(*p.x_range)), float(rng.uniform(*p.y_range))


PLACEMENT_TRIES = 200  # samples of one object's position before its placement is restarted
PLACEMENT_RESTARTS = 50  # whole placements drawn, largest footprint first, after the first


class _Crowded(Exception):
    """One object found no free spot beside those placed before it."""


def _place_objects(
    cfg: SceneConfig, radii: list[float], rng: np.random.Generator
) -> list[tuple[tuple[float, float], float]]:
    """Each object's (xy, yaw), footprint circles of ``radii`` at least
    ``min_separation`` apart. The first placement draws the objects in the config's order, each
    xy then its yaw from ``rng`` (so a placement that fits is the one drawn before); when an
    object finds no free spot in `PLACEMENT_TRIES` samples, the whole placement is drawn again
    from the same generator (a deterministic function of the seed), the largest footprints
    first, up to `PLACEMENT_RESTARTS` times; then a `SceneError`."""
    order = list(range(len(radii)))
    by_size = sorted(order, key=lambda i: -radii[i])
    for attempt in range(PLACEMENT_RESTARTS + 1):
        try:
            return _place_in_order(cfg, radii, order if attempt == 0 else by_size, rng)
        except _Crowded:
            continue
    raise SceneError(
        f"could not place {len(radii)} objects apart in the placement region in "
        f"{PLACEMENT_RESTARTS + 1} placements (footprint radii "
        f"{', '.join(f'{r:.3f}' for r in radii)} m); use fewer or smaller objects or a larger "
        "PlacementConfig"
    )


def _place_in_order(
    cfg: SceneConfig, radii: list[float], order: list[int], rng: np.random.Generator
) -> list[tuple[tuple[float, float], float]]:
    out: dict[int, tuple[tuple[float, float], float]] = {}
    placed: list[tuple[float, float, float]] = [
        (float(pl.xy[0]), float(pl.xy[1]), radii[i]) for i, pl in enumerate(cfg.objects) if pl.xy is not None
    ]
    for i in order:
        pl = cfg.objects[i]
        radius = radii[i]
        if pl.xy is not None:
            xy = (float(pl.xy[0]), float(pl.xy[1]))
        else:
            for _ in range(PLACEMENT_TRIES):
                xy = _sample_xy(cfg, radius, rng)
                if all(
                    np.hypot(xy[0] - px, xy[1] - py) > radius + pr + cfg.placement.min_separation
                    for px, py, pr in placed
                ):
                    break
            else:
                raise _Crowded
            placed.append((xy[0], xy[1], radius))
        _check_on_table(cfg, pl.name, xy, radius)
        yaw = (
            pl.yaw
            if pl.yaw is not None
            else (float(rng.uniform(-np.pi, np.pi)) if cfg.placement.random_yaw else 0.0)
        )
        out[i] = (xy, float(yaw))
    return [out[i] for i in range(len(radii))]


def _check_on_table(cfg: SceneConfig, name: str, xy: tuple[float, float], radius: float) -> None:
    t = cfg.table
    lo = np.array(t.center_xy) - np.array(t.size_xy) / 2
    hi = np.array(t.center_xy) + np.array(t.size_xy) / 2
    x, y = xy
    if not (lo[0] + radius <= x <= hi[0] - radius and lo[1] + radius <= y <= hi[1] - radius):
        raise SceneError(
            f"object {name!r} at xy=({x:.3f}, {y:.3f}) with footprint radius {radius:.3f} m is off "
            f"the table (x in [{lo[0]:.3f}, {hi[0]:.3f}], y in [{lo[1]:.3f}, {hi[1]:.3f}]); "
            "move it or enlarge TableConfig.size_xy"
        )


def build_scene(
    cfg: SceneConfig | None = None,
    robot: RobotModel | None = None,
    user_objects: Mapping[str, ObjectSpec] | None = None,
) -> Scene:
    """Compile the scene of ``cfg``. Objects are looked up in ``user_objects`` first, then in the
    built-in library. Raises SceneError for unknown objects, objects off the table, or objects
    that are not at rest where placed (`PlacementConfig`): a sampled placement is redrawn from
    the seeded generator first, up to ``max_redraws`` times."""
    cfg = cfg or SceneConfig()
    robot = robot or RobotModel.lbr4_allegro()
    rng = np.random.default_rng(cfg.seed)
    p = cfg.placement
    sampled = any(pl.xy is None or pl.yaw is None for pl in cfg.objects)
    report = ""
    for redraw in range(p.max_redraws + 1 if sampled else 1):
        scene = _build_once(cfg, robot, user_objects, rng)
        moving = [
            i
            for i in range(scene.n_objects)
            if scene.rest_tilt_deg[i] > p.max_tilt_deg
            or scene.rest_drift[i] > p.max_drift
            or scene.rest_speed[i] > p.max_speed
        ]
        if not moving:
            return replace(scene, placement_redraws=redraw)
        report = "; ".join(
            f"{scene.objects[i].name}: tilted {scene.rest_tilt_deg[i]:.1f} deg, slid "
            f"{100 * scene.rest_drift[i]:.1f} cm, moving at {100 * scene.rest_speed[i]:.1f} cm/s"
            for i in moving
        )
    raise SceneError(
        f"objects not at rest where placed after {redraw + 1} placement(s) ({report}); the object "
        "topples or rolls on the table: give it a stable pose (e.g. re-orient the mesh so it stands "
        "on a face) or loosen PlacementConfig.max_tilt_deg / max_drift / max_speed"
    )


def _build_once(
    cfg: SceneConfig,
    robot: RobotModel,
    user_objects: Mapping[str, ObjectSpec] | None,
    rng: np.random.Generator,
) -> Scene:
    spec = robot.spec()
    spec.modelname = "fpte_scene"
    base_xyz = np.array(cfg.robot_base_xyz, dtype=float)
    spec.body(robot.base_body).pos = base_xyz
    wb = spec.worldbody
    # lighting and floor
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    wb.add_light(pos=[0.6, 0.0, 3.0], dir=[0, 0, -1], diffuse=[0.6, 0.6, 0.6], castshadow=False)
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], rgba=[0.85, 0.85, 0.82, 1])
    # pedestal under the robot base: static, touches nothing that moves
    if base_xyz[2] > 0.01:
        wb.add_geom(
            name="pedestal",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[base_xyz[0], base_xyz[1], base_xyz[2] / 2],
            size=[0.12, 0.12, base_xyz[2] / 2 - 1e-3],
            rgba=[0.3, 0.3, 0.33, 1],
        )
    # table
    t = cfg.table
    if t.height <= 0 or min(t.size_xy) <= 0:
        raise SceneError(f"table height and size must be positive, got {t}")
    table = wb.add_body(name=TABLE_BODY, pos=[t.center_xy[0], t.center_xy[1], t.height])
    table.add_geom(
        name="table_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0, 0, -t.thickness / 2],
        size=[t.size_xy[0] / 2, t.size_xy[1] / 2, t.thickness / 2],
        friction=[t.friction, 0.005, 0.0001],
        rgba=[0.62, 0.5, 0.38, 1],
        # MuJoCo mixes two geoms' friction by taking the larger unless their priorities differ:
        # the table (2) sets object-table friction, the object (1) hand-object friction
        priority=TABLE_PRIORITY,
    )
    leg_h = t.height - t.thickness
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        table.add_geom(
            name=f"table_leg{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[
                sx * (t.size_xy[0] / 2 - 0.03),
                sy * (t.size_xy[1] / 2 - 0.03),
                -t.thickness - leg_h / 2,
            ],
            size=[0.025, 0.025, leg_h / 2],
            rgba=[0.45, 0.36, 0.27, 1],
        )
    # obstacles: one static body
    obst = wb.add_body(name=OBSTACLE_BODY)
    for ob in cfg.obstacles:
        obst.add_geom(
            name=f"obstacle_{ob.name}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=list(ob.center),
            quat=quat_from_axis_angle((0.0, 0.0, 1.0), ob.yaw),
            size=list(ob.half_size),
            rgba=[0.4, 0.55, 0.7, 1],
        )
    # camera
    c: CameraConfig = cfg.camera
    cam_pos = np.array(c.pos, dtype=float)
    wb.add_camera(
        name=CAMERA_NAME,
        pos=cam_pos,
        quat=_look_at_quat(cam_pos, np.array(c.lookat, dtype=float)),
        fovy=c.fovy_deg,
    )
    # objects
    specs: list[ObjectSpec] = []
    for pl in cfg.objects:
        if user_objects is not None and pl.name in user_objects:
            ospec = user_objects[pl.name]
        else:
            ospec = get_object(pl.name)
        specs.append(ospec.scaled(pl.scale) if pl.scale != 1.0 else ospec)
    poses = _place_objects(cfg, [float(o.footprint_radius()) for o in specs], rng)
    for i, (ospec, (xy, yaw)) in enumerate(zip(specs, poses, strict=True)):
        z = t.height + float(ospec.resting_height()) + 1e-3
        ospec.add_to_spec(
            spec, object_body(i), np.array([xy[0], xy[1], z]), quat_from_axis_angle((0.0, 0.0, 1.0), yaw)
        )
        for g in spec.body(object_body(i)).geoms:
            g.priority = OBJECT_PRIORITY
    # contact sensors
    for i in range(len(specs)):
        _add_contact_sensor(spec, f"robot_obj{i}", robot.base_body, object_body(i), True)
        _add_contact_sensor(spec, f"hand_obj{i}", robot.hand_root_body, object_body(i), True)
        for f in FINGERS:  # each finger's subtree (its links and tip), not the palm
            _add_contact_sensor(spec, f"{f}_obj{i}", f"{f}_base", object_body(i), False)
        _add_contact_sensor(spec, f"table_obj{i}", TABLE_BODY, object_body(i), False)
    _add_contact_sensor(spec, "robot_table", robot.base_body, TABLE_BODY, True)
    _add_contact_sensor(spec, "hand_table", robot.hand_root_body, TABLE_BODY, True)
    _add_contact_sensor(spec, "robot_obstacle", robot.base_body, OBSTACLE_BODY, True)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise SceneError(f"scene does not compile: {exc}") from exc
    return _finish(cfg, robot, model, tuple(specs))


def _body_subtree(model: mujoco.MjModel, root: int) -> np.ndarray:
    ids = [root]
    for b in range(model.nbody):
        p = b
        while p > 0:
            p = int(model.body_parentid[p])
            if p == root:
                ids.append(b)
                break
    return np.array(sorted(set(ids)))


def _finish(
    cfg: SceneConfig, robot: RobotModel, model: mujoco.MjModel, specs: tuple[ObjectSpec, ...]
) -> Scene:
    def jid(n: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)

    def bid(n: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)

    joints = [jid(j) for j in robot.joint_names]
    qadr = model.jnt_qposadr[joints].copy()
    dofadr = model.jnt_dofadr[joints].copy()
    act_of_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
    acts = np.array([act_of_joint[j] for j in joints])
    robot_bodies = _body_subtree(model, bid(robot.base_body))
    hand_bodies = _body_subtree(model, bid(robot.hand_root_body))
    geom_body = model.geom_bodyid
    robot_geoms = np.flatnonzero(np.isin(geom_body, robot_bodies))
    hand_geoms = np.flatnonzero(np.isin(geom_body, hand_bodies))
    table_geoms = np.flatnonzero(geom_body == bid(TABLE_BODY))
    obstacle_geoms = np.flatnonzero(geom_body == bid(OBSTACLE_BODY))
    obj_ids = np.array([bid(object_body(i)) for i in range(len(specs))], dtype=int)
    obj_geoms = tuple(np.flatnonzero(geom_body == b) for b in obj_ids)
    obj_qadr = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in obj_ids], dtype=int)
    sensor_adr = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, s): int(model.sensor_adr[s])
        for s in range(model.nsensor)
    }
    T_world_base = np.eye(4)
    T_world_base[:3, 3] = cfg.robot_base_xyz
    q_start = _start_posture(cfg, robot, model, qadr, dofadr, robot_geoms, table_geoms, obstacle_geoms)
    # settle the objects with the robot holding its start posture
    d = mujoco.MjData(model)
    d.qpos[qadr] = q_start
    d.ctrl[acts] = q_start
    mujoco.mj_forward(model, d)
    placed = [d.qpos[a : a + 7].copy() for a in obj_qadr]
    n_settle = int(round((cfg.settle_time + cfg.placement.rest_check_time) / model.opt.timestep))
    for _ in range(n_settle):
        mujoco.mj_step(model, d)
    if not np.all(np.isfinite(d.qpos)):
        raise SceneError("the scene diverged while its objects settled; check object sizes and masses")
    tilt, drift, speed = [], [], []
    # the angular speed counts at the object's own reach (half its largest extent, at most
    # 0.1 m): the surface speed, so the contact jitter of a 2 cm object is not read as rolling
    reach = [min(0.1, 0.5 * float(np.max(s.extents()))) for s in specs]
    for a, dof, q0, r in zip(
        obj_qadr, model.jnt_dofadr[model.body_jntadr[obj_ids]], placed, reach, strict=True
    ):
        q1 = d.qpos[a + 3 : a + 7]
        z0 = quat_wxyz_to_matrix(q0[3:7] / np.linalg.norm(q0[3:7]))[:, 2]  # body z in the world
        z1 = quat_wxyz_to_matrix(q1 / np.linalg.norm(q1))[:, 2]
        tilt.append(float(np.degrees(np.arccos(np.clip(z0 @ z1, -1.0, 1.0)))))
        drift.append(float(np.linalg.norm(d.qpos[a : a + 2] - q0[:2])))
        v = d.qvel[dof : dof + 6]
        speed.append(float(max(np.linalg.norm(v[:3]), r * np.linalg.norm(v[3:]))))
    qpos_init = d.qpos.copy()
    qpos_init[qadr] = q_start
    return Scene(
        config=cfg,
        robot=robot,
        model=model,
        objects=specs,
        T_world_base=T_world_base,
        qpos_init=qpos_init,
        robot_qadr=qadr,
        robot_dofadr=dofadr,
        robot_actuators=acts,
        object_qadr=obj_qadr,
        object_body_ids=obj_ids,
        robot_geoms=robot_geoms,
        hand_geoms=hand_geoms,
        table_geoms=table_geoms,
        obstacle_geoms=obstacle_geoms,
        object_geoms=obj_geoms,
        sensor_adr=sensor_adr,
        rest_tilt_deg=tuple(tilt),
        rest_drift=tuple(drift),
        rest_speed=tuple(speed),
        q_start=q_start,
    )


def _start_posture(
    cfg: SceneConfig,
    robot: RobotModel,
    model: mujoco.MjModel,
    qadr: np.ndarray,
    dofadr: np.ndarray,
    robot_geoms: np.ndarray,
    table_geoms: np.ndarray,
    obstacle_geoms: np.ndarray,
) -> np.ndarray:
    if cfg.robot_start is not None:
        q = np.asarray(cfg.robot_start, dtype=float)
        if q.shape != (robot.n_joints,) or not np.all(np.isfinite(q)):
            raise SceneError(
                f"SceneConfig.robot_start must be {robot.n_joints} finite joint values, got {q.shape}"
            )
        robot.check_configuration(q, "SceneConfig.robot_start")
        return q
    from fpte.scene.start_posture import choose_start

    choice = choose_start(model, robot, qadr, dofadr, robot_geoms, table_geoms, obstacle_geoms)
    return choice.q

"""PyBullet wrapper: a fixed-base arm driven by joint torques. No ROS in here."""

from __future__ import annotations

import contextlib
import math
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pybullet as p

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.gains import joint_vector
from jointctl_ros.core.robots import pybullet_data_path
from sim_bridge import urdf as urdf_tools
from sim_bridge.config import DEFAULT_EFFORT_LIMIT
from sim_bridge.urdf import UrdfError
from sim_bridge.window import (
    CameraView,
    Silhouette,
    WindowOptions,
    aabb_corners,
    frame_distance,
    recentre,
    set_window_title,
    silhouette,
)

TIMEOUT_POLICIES = ("brake", "zero", "damp")
# Size [px] of the headless renders that fit the GUI camera to the robot's silhouette.
_FIT_RENDER = (160, 120)
# Fraction of the view's half-width/height the framed robot may take.
_FIT_FILL = 0.85
# Bisection steps of the camera distance: 3 % of the box-based distance, in about half a
# second of TinyRenderer time per step for the Panda's meshes on a busy machine.
_FIT_STEPS = 5


class SimulatorError(ValueError):
    """The simulator cannot be built as asked (bad URDF, joint, length, value)."""


def load_urdf_text(urdf: str | Path) -> tuple[str, Path | None]:
    """URDF text and its folder (None for XML given as a string)."""
    text = str(urdf)
    if text.lstrip().startswith("<"):
        return text, None
    path = Path(text)
    if not path.is_file():
        raise SimulatorError(f"URDF file not found: {path}")
    return path.read_text(), path.resolve().parent


def _per_joint(name: str, value: Any, n: int, default: float = 0.0) -> np.ndarray:
    """None -> default, scalar -> broadcast, sequence -> n finite entries >= 0."""
    try:
        return joint_vector(name, default if value is None else value, n, allow_zero=True)
    except ConfigError as exc:
        raise SimulatorError(str(exc)) from None


class Simulator:
    """A torque-controlled fixed-base arm in its own pybullet physics client.

    One private physics client per :class:`Simulator` (``DIRECT`` by default, ``GUI`` on
    request); every pybullet call names that client. Joints are addressed by NAME:
    pybullet's joint indices also count fixed joints.

    What the wrapper does about pybullet's defaults (each would otherwise make the simulated
    arm differ from the URDF the controller models):

    * loads with ``URDF_USE_INERTIA_FROM_FILE`` and a fixed base;
    * movable joints that are not controlled are rewritten into ``fixed`` joints at their
      locked position before loading (an exact weld, like pinocchio's reduced model);
    * removes the hidden link/joint damping (``changeDynamics``) and the default velocity
      motors (which would otherwise hold every joint);
    * applies the torque with ``TORQUE_CONTROL`` before every ``stepSimulation`` (it does
      not persist) and remembers it, because pybullet reports 0 applied torque in torque
      mode.

    Deliberate model mismatches (the controller does not know them):

    * ``joint_friction`` f [Nm]: Coulomb friction by pybullet's velocity-motor trick, a
      velocity motor with target 0 and maximum force f. It is solved implicitly by the
      constraint solver, so it is stable for every link inertia and gives true stiction (an
      explicit −f·tanh(q̇/ε) at 1 kHz chatters on light wrist links).
    * ``joint_damping`` d [Nm·s/rad]: viscous −d·q̇ added to the motor torque, evaluated
      with the velocity at the start of the step and divided by (1 + d·Δt/B_ii(q)) so that a
      large d on a light link cannot make the explicit step unstable (see damping_torque).
    * ``payload_mass`` / ``payload_offset``: an extra link with that mass (tiny inertia) on
      a fixed joint at ``payload_offset`` in the frame of the last link of the controlled
      chain (the child link of the deepest controlled joint), written into the URDF before
      loading.

    The published/returned "applied torque" is the motor torque (the clamped command), not
    including friction or damping.

    With ``gui=True`` the window opens as :class:`~sim_bridge.window.WindowOptions` asks: by
    default the camera framed on the robot as drawn, pybullet's side panels and camera
    previews hidden, and the title set through X11 (pybullet has no option for it).

    Args:
        urdf: path to a ``.urdf`` file or the URDF XML text.
        joints: controlled joints by name, in the order every array uses. Default: all
            movable joints in URDF order.
        initial_positions: [rad]/[m] per controlled joint (default zeros); ``reset()``
            returns here.
        time_step: physics step [s].
        gravity: z component of gravity [m/s²].
        default_effort_limit: |τ| bound [Nm or N] of a joint whose URDF gives no effort
            limit (effort 0 or missing): its torque is clamped to it and its brake
            pushes with at most that much.
        gui: open pybullet's GUI instead of ``DIRECT``.
        window: how the GUI window opens (camera, panels, title); default: framed on
            the robot, panels off, pybullet's title.
        joint_friction: Coulomb friction per joint [Nm] (scalar broadcasts).
        joint_damping: viscous damping per joint [Nm·s/rad] (scalar broadcasts).
        payload_mass: extra point-ish mass [kg] on the last link of the controlled chain.
        payload_offset: its position in that link's frame [m].
        locked_positions: position of non-controlled movable joints; one not named is
            locked at 0 clipped into its limits (as ``RobotModel`` does).
        mesh_dirs: extra folders to resolve relative mesh names of an XML string in.
    """

    def __init__(
        self,
        urdf: str | Path,
        joints: Sequence[str] | None = None,
        initial_positions: Sequence[float] | None = None,
        time_step: float = 0.001,
        gravity: float = -9.81,
        gui: bool = False,
        default_effort_limit: float = DEFAULT_EFFORT_LIMIT,
        joint_friction: float | Sequence[float] | None = None,
        joint_damping: float | Sequence[float] | None = None,
        payload_mass: float = 0.0,
        payload_offset: Sequence[float] = (0.0, 0.0, 0.0),
        locked_positions: Mapping[str, float] | None = None,
        mesh_dirs: Sequence[str | Path] = (),
        window: WindowOptions | None = None,
    ) -> None:
        self._client: int | None = None
        if not (math.isfinite(time_step) and time_step > 0):
            raise SimulatorError(f"time_step must be finite and > 0 s, got {time_step}")
        if not math.isfinite(gravity):
            raise SimulatorError(f"gravity must be finite, got {gravity}")
        if not (math.isfinite(default_effort_limit) and default_effort_limit > 0):
            raise SimulatorError(
                f"default_effort_limit must be finite and > 0, got {default_effort_limit}"
            )
        self.urdf_text, folder = load_urdf_text(urdf)
        try:
            root = urdf_tools.parse(self.urdf_text)
        except UrdfError as exc:
            raise SimulatorError(str(exc)) from exc
        specs = {j.name: j for j in urdf_tools.movable_joints(root)}
        movable = list(specs)
        joints = list(movable if joints is None else joints)
        if not joints:
            raise SimulatorError("at least one controlled joint is needed")
        if len(set(joints)) != len(joints):
            raise SimulatorError(f"joints listed twice: {joints}")
        for name in joints:
            if name not in specs:
                raise SimulatorError(
                    f"joint {name!r} is not a movable joint of the URDF; "
                    f"movable joints: {', '.join(movable)}"
                )
        self.joint_names: tuple[str, ...] = tuple(joints)
        self.n = len(joints)
        locked_in = dict(locked_positions or {})
        for name, value in locked_in.items():
            if name not in specs:
                raise SimulatorError(f"locked joint {name!r} is not a movable joint of the URDF")
            if name in joints:
                raise SimulatorError(f"joint {name!r} is both controlled and locked")
            if not math.isfinite(value):
                raise SimulatorError(f"locked position of {name!r} is not finite: {value}")
        self.locked_positions: dict[str, float] = {}
        for name in movable:
            if name not in joints:
                s = specs[name]
                self.locked_positions[name] = float(
                    locked_in.get(name, min(max(0.0, s.lower), s.upper))
                )
        q0 = np.zeros(self.n) if initial_positions is None else np.asarray(initial_positions)
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (self.n,) or not np.all(np.isfinite(q0)):
            raise SimulatorError(
                f"initial_positions: needs {self.n} finite values, got {np.ravel(q0).tolist()}"
            )
        self.initial_positions = q0.copy()
        self.initial_positions.flags.writeable = False
        self._friction = _per_joint("joint_friction", joint_friction, self.n)
        self._damping = _per_joint("joint_damping", joint_damping, self.n)
        payload_offset = tuple(float(v) for v in payload_offset)
        if len(payload_offset) != 3 or not all(math.isfinite(v) for v in payload_offset):
            raise SimulatorError(f"payload_offset: needs 3 finite values, got {payload_offset}")
        if not (math.isfinite(payload_mass) and payload_mass >= 0):
            raise SimulatorError(f"payload_mass must be finite and >= 0 kg, got {payload_mass}")
        self.tip_link = urdf_tools.chain_tip(root, self.joint_names)
        self.payload_mass = float(payload_mass)
        self.payload_offset = payload_offset

        # ---- the URDF pybullet actually loads
        urdf_tools.lock_joints(root, self.locked_positions)
        if payload_mass > 0:
            urdf_tools.add_payload(root, self.tip_link, payload_mass, payload_offset)
        dirs = [Path(d) for d in mesh_dirs] + ([folder] if folder else [])
        self.dropped_meshes = urdf_tools.absolutize_meshes(root, [*dirs, pybullet_data_path()])
        self.loaded_urdf_text = urdf_tools.to_text(root)

        self.time_step = float(time_step)
        self._client = p.connect(p.GUI if gui else p.DIRECT)
        if self._client < 0:
            raise SimulatorError("pybullet could not connect (GUI needs a display)")
        cid = self._client
        if gui:
            # Drawing every link as it loads is slow in the GUI; the frame comes at the end.
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=cid)
        p.setAdditionalSearchPath(str(pybullet_data_path()), physicsClientId=cid)
        p.setGravity(0, 0, float(gravity), physicsClientId=cid)
        p.setTimeStep(self.time_step, physicsClientId=cid)
        with tempfile.TemporaryDirectory(prefix="sim_bridge-") as tmp:
            path = Path(tmp) / "robot.urdf"
            path.write_text(self.loaded_urdf_text)
            try:
                self._body = p.loadURDF(
                    str(path),
                    useFixedBase=True,
                    flags=p.URDF_USE_INERTIA_FROM_FILE,
                    physicsClientId=cid,
                )
            except p.error as exc:
                self.close()
                raise SimulatorError(f"pybullet cannot load the URDF: {exc}") from exc
        body = self._body
        joint_index: dict[str, int] = {}
        self._link_index: dict[str, int] = {
            p.getBodyInfo(body, physicsClientId=cid)[0].decode(): -1
        }
        movable_idx: list[int] = []
        limits: dict[str, float] = {}
        for j in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, j, physicsClientId=cid)
            name = info[1].decode()
            joint_index[name] = j
            self._link_index[info[12].decode()] = j
            if info[2] != p.JOINT_FIXED:
                movable_idx.append(j)
                limits[name] = float(info[10]) if info[10] > 0 else default_effort_limit
        self._idx = [joint_index[name] for name in self.joint_names]
        # calculateMassMatrix wants every movable joint, in pybullet order.
        self._movable_idx = movable_idx
        self._mm_perm = [movable_idx.index(j) for j in self._idx]
        if sorted(self._idx) != movable_idx:  # pragma: no cover - locked joints are welded
            raise SimulatorError(
                "internal: pybullet reports movable joints that are not controlled"
            )
        self.effort_limit = np.array([limits[n] for n in self.joint_names])
        self.effort_limit.flags.writeable = False
        for link in range(-1, p.getNumJoints(body, physicsClientId=cid)):
            p.changeDynamics(
                body,
                link,
                linearDamping=0.0,
                angularDamping=0.0,
                jointDamping=0.0,
                physicsClientId=cid,
            )
        self._wrenches: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._applied = np.zeros(self.n)
        self._braked = False
        self._brake_q = np.zeros(self.n)
        self.sim_time = 0.0
        self.step_count = 0
        self.reset()
        self.camera: CameraView | None = None
        if gui:
            self._open_window(window or WindowOptions())

    def _open_window(self, options: WindowOptions) -> None:
        """Panels, camera and title of the GUI window, as ``options`` ask."""
        cid = self._cid
        shown = int(options.panels)
        for flag in (
            p.COV_ENABLE_GUI,
            p.COV_ENABLE_RGB_BUFFER_PREVIEW,
            p.COV_ENABLE_DEPTH_BUFFER_PREVIEW,
            p.COV_ENABLE_SEGMENTATION_MARK_PREVIEW,
        ):
            p.configureDebugVisualizer(flag, shown, physicsClientId=cid)
        boxes = self.link_boxes()
        # The corners of every link's box, not of one box around the robot: an arm's
        # overall box is mostly empty, and its near corners would push the camera back.
        corners = np.vstack([aabb_corners(lo, hi) for lo, hi in boxes])
        lower, upper = corners.min(axis=0), corners.max(axis=0)
        centre = (lower + upper) / 2
        target = options.target or (float(centre[0]), float(centre[1]), float(centre[2]))
        distance = options.distance
        # The rotation does not depend on the distance. pybullet's own camera reports a
        # reset only frames later, so the view is computed here; the field of view
        # (fixed by the window's size) is read from the camera.
        view = np.asarray(
            p.computeViewMatrixFromYawPitchRoll(
                list(target), 1.0, options.yaw, options.pitch, 0.0, 2, physicsClientId=cid
            ),
            float,
        ).reshape(4, 4)
        rotation = view[:3, :3].T  # column-major: the transpose of the row-major rotation
        proj = list(p.getDebugVisualizerCamera(physicsClientId=cid)[3])
        if distance is None:
            target, distance = self._fit_camera(
                corners, np.asarray(target, float), options, rotation, proj
            )
        self.camera = CameraView(float(distance), options.yaw, options.pitch, target)
        p.resetDebugVisualizerCamera(
            self.camera.distance,
            options.yaw,
            options.pitch,
            list(self.camera.target),
            physicsClientId=cid,
        )
        p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=cid)
        if options.title:
            set_window_title(options.title)

    def _fit_camera(
        self,
        corners: np.ndarray,
        target: np.ndarray,
        options: WindowOptions,
        rotation: np.ndarray,
        proj: list[float],
    ) -> tuple[tuple[float, float, float], float]:
        """(target, distance) at which the robot, as drawn, fills most of the view.

        Every link's box is in view from the box-based distance, but the boxes are looser
        than the meshes; small headless renders of the silhouette then search for the
        closest distance at which the re-centred robot still fits. The search is a
        bisection because the GUI's wide field of view makes near links grow faster
        than the rest as the camera comes in.
        """
        cid = self._cid
        tan_fov = (1.0 / proj[0], 1.0 / proj[5])
        far = frame_distance(corners, target, rotation, tan_fov)
        near = 0.2 * far

        def look(focus: np.ndarray, distance: float) -> Silhouette | None:
            view = p.computeViewMatrixFromYawPitchRoll(
                focus.tolist(), distance, options.yaw, options.pitch, 0.0, 2, physicsClientId=cid
            )
            width, height = _FIT_RENDER
            seg = p.getCameraImage(
                width, height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid
            )[4]
            return silhouette(np.asarray(seg).reshape(height, width) == self._body)

        focus = target
        movable = options.target is None  # a target the user gave stays
        seen = look(focus, far)
        if seen is not None and movable:
            focus = recentre(focus, far, rotation, tan_fov, seen.centre)
        for _ in range(_FIT_STEPS):
            mid = (near + far) / 2
            seen = look(focus, mid)
            if seen is None or seen.clipped or seen.half > _FIT_FILL:
                near = mid
            else:
                far = mid
                if movable:
                    focus = recentre(focus, mid, rotation, tan_fov, seen.centre)
        return (float(focus[0]), float(focus[1]), float(focus[2])), far

    def link_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(lower, upper) corners [m] of each link's axis-aligned box at the current pose."""
        cid = self._cid
        boxes = []
        for link in range(-1, p.getNumJoints(self._body, physicsClientId=cid)):
            lower, upper = p.getAABB(self._body, link, physicsClientId=cid)
            boxes.append((np.asarray(lower, float), np.asarray(upper, float)))
        return boxes

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self._client is not None and self._client >= 0:
            with contextlib.suppress(p.error):
                p.disconnect(physicsClientId=self._client)
        self._client = None

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()

    @property
    def _cid(self) -> int:
        if self._client is None:
            raise SimulatorError("the simulator is closed")
        return self._client

    # ------------------------------------------------------------------ state
    @property
    def link_names(self) -> tuple[str, ...]:
        return tuple(self._link_index)

    @property
    def braked(self) -> bool:
        return self._braked

    @property
    def joint_friction(self) -> np.ndarray:
        return self._friction.copy()

    @property
    def joint_damping(self) -> np.ndarray:
        return self._damping.copy()

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q̇, applied motor torque of the last step), each (n,), in ``joints`` order."""
        states = p.getJointStates(self._body, self._idx, physicsClientId=self._cid)
        q = np.fromiter((s[0] for s in states), float, self.n)
        dq = np.fromiter((s[1] for s in states), float, self.n)
        return q, dq, self._applied.copy()

    def reset(self, positions: npt.ArrayLike | None = None) -> None:
        """Back to the initial positions (or ``positions``) at zero velocity.

        Releases the brakes and zeroes the applied torque; the simulated time keeps
        running (a clock must not go backwards). Wrenches stay until cleared.
        """
        q = self.initial_positions if positions is None else np.asarray(positions, float)
        if q.shape != (self.n,) or not np.all(np.isfinite(q)):
            raise SimulatorError(f"reset: needs {self.n} finite positions")
        for j, qj in zip(self._idx, q, strict=True):
            p.resetJointState(self._body, j, float(qj), 0.0, physicsClientId=self._cid)
        self._release()
        self._applied = np.zeros(self.n)

    # ------------------------------------------------------------------ stepping
    def clamp(self, tau: npt.ArrayLike) -> np.ndarray:
        """Torque clipped into the URDF effort limits; raises on wrong length / NaN."""
        t = np.asarray(tau, dtype=float)
        if t.shape != (self.n,):
            raise SimulatorError(f"torque needs {self.n} values, got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise SimulatorError(f"torque must be finite, got {t.tolist()}")
        return np.clip(t, -self.effort_limit, self.effort_limit)

    def step(self, tau: npt.ArrayLike) -> np.ndarray:
        """Apply ``tau`` (clamped to the effort limits) for one step; returns it."""
        applied = self.clamp(tau)
        if self._braked:
            self._release()
        cid = self._cid
        total = applied + self.damping_torque(self._damping) if np.any(self._damping) else applied
        p.setJointMotorControlArray(
            self._body, self._idx, p.TORQUE_CONTROL, forces=total.tolist(), physicsClientId=cid
        )
        self._step_physics()
        self._applied = applied
        return applied.copy()

    def brake(self) -> None:
        """Engage the brakes at the current position (no-op when engaged)."""
        if self._braked:
            return
        self._brake_q = self.state()[0]
        force = self.effort_limit
        p.setJointMotorControlArray(
            self._body,
            self._idx,
            p.POSITION_CONTROL,
            targetPositions=self._brake_q.tolist(),
            targetVelocities=[0.0] * self.n,
            forces=force.tolist(),
            positionGains=[1.0] * self.n,
            velocityGains=[1.0] * self.n,
            physicsClientId=self._cid,
        )
        self._braked = True

    def hold(self) -> np.ndarray:
        """One step with the brakes engaged (engages them first); returns brake torque.

        The brake is pybullet's position motor at the braked position with the joint's
        effort limit as maximum force, solved implicitly (a stiff, non-backdrivable hold
        up to the effort limit). The returned/stored torque is what pybullet reports the
        motor applied.
        """
        self.brake()
        self._step_physics()
        states = p.getJointStates(self._body, self._idx, physicsClientId=self._cid)
        self._applied = np.fromiter((s[3] for s in states), float, self.n)
        return self._applied.copy()

    def damping_torque(self, d: npt.ArrayLike) -> np.ndarray:
        """Viscous torque −d·q̇, made unconditionally stable for the explicit step.

        Each joint gets −d/(1 + d·Δt/B_ii(q))·q̇: for d·Δt ≪ B_ii (the usual case) this is
        −d·q̇; for a damping too stiff for a light link at this step it saturates at the
        largest damping the step can integrate (≈ B_ii/Δt) instead of blowing up.
        """
        q, dq, _ = self.state()
        d = np.asarray(d, dtype=float)
        b = np.diag(self.mass_matrix(q))
        return -d / (1.0 + d * self.time_step / b) * dq

    def idle_step(self) -> None:
        """Advance the clock by one step without integrating the physics.

        The arm stays exactly where it is (an ideal hold, applied torque 0). The bridge
        uses it before the first command ever arrived, so that however long a controller
        takes to start, its trajectory begins from exactly the initial state.
        """
        self._applied = np.zeros(self.n)
        self.step_count += 1
        self.sim_time = self.step_count * self.time_step

    def step_timeout(self, policy: str, damping: float = 0.0) -> np.ndarray:
        """One step under a watchdog timeout policy: ``brake``, ``zero`` or ``damp``."""
        if policy == "brake":
            return self.hold()
        if policy == "zero":
            return self.step(np.zeros(self.n))
        if policy == "damp":
            return self.step(self.damping_torque(np.full(self.n, float(damping))))
        raise SimulatorError(f"unknown timeout policy {policy!r}; known: {TIMEOUT_POLICIES}")

    def _release(self) -> None:
        """Torque mode: velocity motors only as friction (force f, 0 when frictionless)."""
        p.setJointMotorControlArray(
            self._body,
            self._idx,
            p.VELOCITY_CONTROL,
            targetVelocities=[0.0] * self.n,
            forces=self._friction.tolist(),
            physicsClientId=self._cid,
        )
        self._braked = False

    def _step_physics(self) -> None:
        cid = self._cid
        for link, (force, torque) in self._wrenches.items():
            pos = self._link_origin(link)
            if np.any(force):
                p.applyExternalForce(
                    self._body, link, force.tolist(), pos, p.WORLD_FRAME, physicsClientId=cid
                )
            if np.any(torque):
                p.applyExternalTorque(
                    self._body, link, torque.tolist(), p.WORLD_FRAME, physicsClientId=cid
                )
        p.stepSimulation(physicsClientId=cid)
        self.step_count += 1
        self.sim_time = self.step_count * self.time_step

    # ------------------------------------------------------------------ wrenches
    def _link(self, link_name: str) -> int:
        if link_name not in self._link_index:
            raise SimulatorError(
                f"unknown link {link_name!r}; links: {', '.join(self._link_index)}"
            )
        return self._link_index[link_name]

    def _link_origin(self, link: int) -> list[float]:
        if link == -1:
            return list(p.getBasePositionAndOrientation(self._body, physicsClientId=self._cid)[0])
        state = p.getLinkState(
            self._body, link, computeForwardKinematics=True, physicsClientId=self._cid
        )
        return list(state[4])  # worldLinkFramePosition: the URDF link frame, not the COM

    def set_wrench(
        self,
        link_name: str,
        force: Sequence[float] = (0.0, 0.0, 0.0),
        torque: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        """World-frame force [N] at the link's URDF frame origin and torque [Nm].

        Applied on every step until cleared; a zero wrench clears that link's wrench.
        """
        link = self._link(link_name)
        f = np.asarray(force, dtype=float)
        t = np.asarray(torque, dtype=float)
        if f.shape != (3,) or t.shape != (3,) or not np.all(np.isfinite(np.r_[f, t])):
            raise SimulatorError("wrench: force and torque need 3 finite values each")
        if np.any(f) or np.any(t):
            self._wrenches[link] = (f, t)
        else:
            self._wrenches.pop(link, None)

    # ------------------------------------------------------------------ for tests/tools
    def mass_matrix(self, q: npt.ArrayLike | None = None) -> np.ndarray:
        """pybullet's joint-space inertia matrix at ``q`` (default: now), ``joints`` order."""
        qq = self.state()[0] if q is None else np.asarray(q, dtype=float)
        full = np.zeros(len(self._movable_idx))
        full[self._mm_perm] = qq
        M = np.asarray(p.calculateMassMatrix(self._body, full.tolist(), physicsClientId=self._cid))
        return M[np.ix_(self._mm_perm, self._mm_perm)]

    def render(
        self,
        width: int = 320,
        height: int = 240,
        target: Sequence[float] = (0.0, 0.0, 0.5),
        distance: float = 2.0,
        yaw: float = 50.0,
        pitch: float = -25.0,
    ) -> np.ndarray:
        """RGB image (height, width, 3) uint8 from the headless TinyRenderer."""
        cid = self._cid
        view = p.computeViewMatrixFromYawPitchRoll(
            list(target), distance, yaw, pitch, 0.0, 2, physicsClientId=cid
        )
        proj = p.computeProjectionMatrixFOV(60.0, width / height, 0.05, 10.0, physicsClientId=cid)
        img = p.getCameraImage(
            width,
            height,
            view,
            proj,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=cid,
        )
        rgba = np.asarray(img[2], dtype=np.uint8).reshape(height, width, 4)
        return rgba[:, :, :3].copy()

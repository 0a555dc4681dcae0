"""A strip of rendered frames of a recorded motion (PyBullet's headless TinyRenderer)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jointctl_ros.core import robots
from jointctl_ros.experiments import plots
from jointctl_ros.experiments.recording import Recording


def _frames(
    robot: str, joint_names: Sequence[str], poses: Sequence[np.ndarray], size: tuple[int, int]
) -> list[np.ndarray]:
    import pybullet as p  # only when a strip is wanted

    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(robots.urdf_path(robot)), useFixedBase=True, physicsClientId=cid)
        index = {
            p.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j
            for j in range(p.getNumJoints(body, physicsClientId=cid))
        }
        view = p.computeViewMatrixFromYawPitchRoll(
            [0.3, 0.0, 0.5], 1.15, 40.0, -15.0, 0.0, 2, physicsClientId=cid
        )
        proj = p.computeProjectionMatrixFOV(
            60.0, size[0] / size[1], 0.05, 10.0, physicsClientId=cid
        )
        frames = []
        for q in poses:
            for name, value in zip(joint_names, q, strict=True):
                p.resetJointState(body, index[name], float(value), physicsClientId=cid)
            img = p.getCameraImage(
                size[0], size[1], view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid
            )
            rgba = np.asarray(img[2], dtype=np.uint8).reshape(size[1], size[0], 4)
            frames.append(rgba[:, :, :3].copy())
        return frames
    finally:
        p.disconnect(physicsClientId=cid)


def strip(
    path: Path,
    robot: str,
    rec: Recording,
    t0: float,
    instants: Sequence[float],
    title: str,
    size: tuple[int, int] = (320, 280),
) -> Path:
    """Frames of ``rec`` at ``instants`` [s after t0], side by side in one PNG.

    A private DIRECT client loads the robot's URDF and replays the recorded joint positions;
    nothing is simulated, so no physics settings matter here.
    """
    ks = [int(np.argmin(np.abs(rec.t_c - (t0 + t)))) for t in instants]
    frames = _frames(robot, rec.joint_names, [rec.q_fb[k] for k in ks], size)
    labels = [f"t = {rec.t_c[k] - t0:.2f} s, ‖e‖ = {np.linalg.norm(rec.e[k]):.3f} rad" for k in ks]
    return plots.image_strip(path, frames, labels, title)

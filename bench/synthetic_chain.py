"""URDF text of an n-link serial chain of revolute joints, for cost-vs-DoF scaling."""

from __future__ import annotations

_AXES = ("0 0 1", "0 1 0", "1 0 0")


def joint_names(n: int) -> list[str]:
    return [f"joint_{i}" for i in range(1, n + 1)]


def chain_urdf(n: int, name: str = "chain") -> str:
    """URDF of an ``n``-joint revolute chain (n ≥ 1) as a string.

    Axes cycle z, y, x so that the dynamics are fully coupled (no joint is trivially
    decoupled); every link is a 0.1 m, 1 kg rod with a diagonal inertia. Joint names are
    ``joint_1`` ... ``joint_n``.
    """
    if n < 1:
        raise ValueError(f"a chain needs at least one joint, got n={n}")
    length, mass = 0.1, 1.0
    # Rod about its centre: I = m l²/12 across, a small value along.
    i_across = mass * length**2 / 12.0
    i_along = 1e-4
    parts = [f'<?xml version="1.0"?>\n<robot name="{name}">', '  <link name="link_0"/>']
    for i in range(1, n + 1):
        parts.append(
            f'  <link name="link_{i}">\n'
            "    <inertial>\n"
            f'      <origin xyz="0 0 {length / 2}" rpy="0 0 0"/>\n'
            f'      <mass value="{mass}"/>\n'
            f'      <inertia ixx="{i_across}" ixy="0" ixz="0" iyy="{i_across}" iyz="0"'
            f' izz="{i_along}"/>\n'
            "    </inertial>\n"
            "  </link>"
        )
        offset = 0.0 if i == 1 else length
        parts.append(
            f'  <joint name="joint_{i}" type="revolute">\n'
            f'    <parent link="link_{i - 1}"/>\n'
            f'    <child link="link_{i}"/>\n'
            f'    <origin xyz="0 0 {offset}" rpy="0 0 0"/>\n'
            f'    <axis xyz="{_AXES[(i - 1) % 3]}"/>\n'
            '    <limit lower="-2.9" upper="2.9" effort="200" velocity="2.0"/>\n'
            "  </joint>"
        )
    parts.append("</robot>\n")
    return "\n".join(parts)

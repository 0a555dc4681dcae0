# A robot record: the file name is the robot's name (`urdf_path: panda`, `bringup --config
# panda`, `jointctl-experiment --robot panda`). Fields: CONTRIBUTING.md, "Adding a robot".
description: Franka Emika Panda
urdf: {pybullet_data: franka_panda/panda.urdf}
joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4,
         panda_joint5, panda_joint6, panda_joint7]
# A bent, singularity-free pose [rad]
home: [0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8]
end_effector: panda_link8
# The fingers are not controlled: welded half open in both nodes' models [m]
locked: {panda_finger_joint1: 0.02, panda_finger_joint2: 0.02}
params: ../panda.yaml

# A robot record: the file name is the robot's name (`urdf_path: iiwa`, `bringup --config
# iiwa`, `jointctl-experiment --robot iiwa`). Fields: CONTRIBUTING.md, "Adding a robot".
description: KUKA LBR iiwa 7 R800
urdf: {pybullet_data: kuka_iiwa/model.urdf}
joints: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4,
         lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7]
# A bent, singularity-free pose with real gravity load [rad]
home: [0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0]
end_effector: lbr_iiwa_link_7
params: ../iiwa.yaml

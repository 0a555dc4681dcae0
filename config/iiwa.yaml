# KUKA LBR iiwa 7 (pybullet_data/kuka_iiwa/model.urdf), standard ROS 2 params-file layout.
# Use: sim_bridge --ros-args --params-file config/iiwa.yaml
# Other nodes (e.g. joint_space_controller) get their own top-level section in this file.

# ---- sim_bridge: the PyBullet simulation (contract: docs/bridge.md) ----
sim_bridge:
  ros__parameters:
    urdf_path: iiwa              # a file, or a robot of the registry (config/robots/)
    joints: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4,
             lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7]
    initial_positions: [0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0]   # [rad]
    time_step: 0.001             # [s]
    mode: lockstep               # lockstep | realtime
    real_time_factor: 1.0        # realtime mode only
    max_real_time_factor: 0.0    # lockstep speed limit [sim s / wall s]; 0: none
    lockstep_timeout: 0.1        # [s wall] wait for the answer to a state, then step anyway
    command_timeout: 0.5         # [s wall] watchdog (generous: lockstep on a busy 2-core machine)
    timeout_policy: brake        # brake | zero | damp
    timeout_damping: 5.0         # [Nm s/rad] for damp
    gravity: -9.81               # [m/s^2] along world z
    # Deliberate model mismatch (the controller does not know these):
    joint_friction: 0.0          # [Nm] Coulomb, one value or one per joint
    joint_damping: 0.0           # [Nm s/rad] viscous, one value or one per joint
    payload_mass: 0.0            # [kg] on lbr_iiwa_link_7
    payload_offset: [0.0, 0.0, 0.0]   # [m] in lbr_iiwa_link_7's frame
    qos_best_effort: false       # joint_states/commands best-effort depth 1 (match the controller)
    diagnostics_period: 1.0      # [s wall]
    log_period: 5.0              # [s wall]

# ---- joint_space_controller: the torque controller (contract: docs/controller.md) ----
joint_space_controller:
  ros__parameters:
    urdf_path: iiwa              # must describe the same robot as the bridge's
    joints: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4,
             lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7]
    law: inverse_dynamics        # pd_gravity | inverse_dynamics | impedance | hand_guiding (runtime)
    # PD + gravity: inertia-scaled, kp_i = B_ii(q0) ω², kd_i = 2ζω B_ii(q0) from
    # gains.inertia_scaled_pd_gains(model.B(q0), ω=20 rad/s, ζ=1) at the bridge's
    # initial_positions q0 = [0, 0.5, 0, -1.2, 0, 0.8, 0]. Uniform gains are unstable at
    # 1 kHz here: B_77 ≈ 1e-3 kg m², so kd = 10 would give kd·Δt/B_77 = 10 (must be < 2).
    pd_gravity.kp: [620.4, 1035.0, 197.7, 214.7, 5.058, 3.504, 0.4]     # [Nm/rad]
    pd_gravity.kd: [62.04, 103.5, 19.77, 21.47, 0.5058, 0.3504, 0.04]   # [Nm s/rad]
    # Inverse dynamics: every joint's error obeys ë + 2ζω ė + ω² e = 0 (inertia-free gains).
    inverse_dynamics.omega: 20.0   # [rad/s]
    inverse_dynamics.zeta: 1.0     # [-] critically damped
    # Impedance: M_d ë' + D_d ė' + K_d e' = M_d B⁻¹ τ_ext, i.e. ω = √(K_d/M_d) = 10 rad/s,
    # ζ = D_d / (2√(K_d M_d)) = 1. Scaled by B(q) inside the law, so light joints are fine.
    impedance.stiffness: 50.0      # [Nm/rad]
    impedance.damping: 10.0        # [Nm s/rad]
    impedance.inertia: 0.5         # [kg m²]
    # torque_limits not set: the URDF effort limits (300 Nm each) apply.
    max_torque_rate: 1000.0        # [Nm/s] = 1 Nm per 1 ms step; ~20x the rates seen tracking
    max_tracking_error: 0.3        # [rad] beyond it: fault, hold with damping
    # Hand guiding: τ = g(q) − D·q̇, D_i = 5 s⁻¹ · B_ii(q0): a joint let go slows with a
    # 0.2 s time constant, a push of τ turns it at τ / D_i.
    hand_guiding.damping: [7.75, 12.9, 2.47, 2.68, 0.0632, 0.0438, 0.005]   # [Nm s/rad]
    # Fault damping d_i = 20 s⁻¹ · B_ii(q0): a 50 ms velocity decay on every joint, and
    # d·Δt/B_ii = 0.02 ≪ 1, stable at 1 kHz even on the light wrist.
    fault_damping: [31.0, 51.7, 9.88, 10.7, 0.253, 0.175, 0.02]   # [Nm s/rad]
    state_timeout: 0.5             # [s wall] generous: the test machine is shared and busy
    max_state_future: 0.1          # [s] a state stamped further ahead is refused
    # The period the gains and fault_damping are checked at (the discrete stability rule
    # in docs/controller.md): the bridge's time_step. At runtime the safety limits above
    # may only be tightened; a looser value goes here.
    control_period: 0.001          # [s]
    gravity_compensated_by_driver: false   # the bridge applies exactly our torque
    # ~/controller_state at 100 Hz (a 1 kHz loop): enough to watch, like the 50 Hz
    # state_publish_rate of joint_trajectory_controller; publishing it every cycle costs
    # ~57 µs a cycle, ~12 % of the lockstep rate. Experiments and tests set 1 themselves.
    state_decimation: 10
    qos_best_effort: false         # must match the bridge's qos_best_effort

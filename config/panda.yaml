# Franka Emika Panda (pybullet_data/franka_panda/panda.urdf), standard ROS 2 params-file
# layout. Use: sim_bridge --ros-args --params-file config/panda.yaml
# Other nodes (e.g. joint_space_controller) get their own top-level section in this file.

# ---- sim_bridge: the PyBullet simulation (contract: docs/bridge.md) ----
sim_bridge:
  ros__parameters:
    urdf_path: panda             # a file, or a robot of the registry (config/robots/)
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4,
             panda_joint5, panda_joint6, panda_joint7]
    initial_positions: [0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8]  # [rad]
    # The fingers are not controlled: welded where the robot's record
    # (config/robots/panda.yaml) locks them, a fixed joint in the simulated URDF like
    # pinocchio's reduced model; locked_joints/locked_positions here would override it.
    time_step: 0.001             # [s]
    mode: lockstep               # lockstep | realtime
    real_time_factor: 1.0        # realtime mode only
    max_real_time_factor: 0.0    # lockstep speed limit [sim s / wall s]; 0: none
    lockstep_timeout: 0.1        # [s wall] wait for the answer to a state, then step anyway
    command_timeout: 0.5         # [s wall] watchdog (generous: lockstep on a busy 2-core machine)
    timeout_policy: brake        # brake | zero | damp
    timeout_damping: 2.0         # [Nm s/rad] for damp
    gravity: -9.81               # [m/s^2] along world z
    # Deliberate model mismatch (the controller does not know these):
    joint_friction: 0.0          # [Nm] Coulomb, one value or one per joint
    joint_damping: 0.0           # [Nm s/rad] viscous, one value or one per joint
    payload_mass: 0.0            # [kg] on panda_link7
    payload_offset: [0.0, 0.0, 0.0]   # [m] in panda_link7's frame
    qos_best_effort: false       # joint_states/commands best-effort depth 1 (match the controller)
    diagnostics_period: 1.0      # [s wall]
    log_period: 5.0              # [s wall]

# ---- joint_space_controller: the torque controller (contract: docs/controller.md) ----
joint_space_controller:
  ros__parameters:
    urdf_path: panda             # must describe the same robot as the bridge's
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4,
             panda_joint5, panda_joint6, panda_joint7]
    # The fingers: locked where the record locks them for the bridge too, so both models agree.
    law: inverse_dynamics        # pd_gravity | inverse_dynamics | impedance | hand_guiding (runtime)
    # PD + gravity: inertia-scaled, kp_i = B_ii(q0) ω², kd_i = 2ζω B_ii(q0) from
    # gains.inertia_scaled_pd_gains(model.B(q0), ω=20 rad/s, ζ=1) at the bridge's
    # initial_positions q0 = [0, -0.4, 0, -2.2, 0, 1.9, 0.8].
    pd_gravity.kp: [732.6, 1048.0, 790.7, 678.8, 328.0, 294.8, 240.1]   # [Nm/rad]
    pd_gravity.kd: [73.26, 104.8, 79.07, 67.88, 32.8, 29.48, 24.01]    # [Nm s/rad]
    # Inverse dynamics: every joint's error obeys ë + 2ζω ė + ω² e = 0.
    inverse_dynamics.omega: 20.0   # [rad/s]
    inverse_dynamics.zeta: 1.0     # [-]
    # Impedance: ω = √(K_d/M_d) = 10 rad/s, ζ = D_d / (2√(K_d M_d)) = 1.
    impedance.stiffness: 50.0      # [Nm/rad]
    impedance.damping: 10.0        # [Nm s/rad]
    impedance.inertia: 0.5         # [kg m²]
    # torque_limits not set: the URDF effort limits (87 Nm joints 1-4, 12 Nm joints 5-7).
    max_torque_rate: 1000.0        # [Nm/s] = 1 Nm per 1 ms step
    max_tracking_error: 0.3        # [rad] beyond it: fault, hold with damping
    # Hand guiding: τ = g(q) − D·q̇, D_i = 5 s⁻¹ · B_ii(q0): a joint let go slows with a
    # 0.2 s time constant, a push of τ turns it at τ / D_i.
    hand_guiding.damping: [9.16, 13.1, 9.88, 8.49, 4.10, 3.69, 3.00]   # [Nm s/rad]
    # Fault damping d_i = 20 s⁻¹ · B_ii(q0): a 50 ms velocity decay, d·Δt/B_ii = 0.02.
    fault_damping: [36.6, 52.4, 39.5, 33.9, 16.4, 14.7, 12.0]   # [Nm s/rad]
    state_timeout: 0.5             # [s wall]
    max_state_future: 0.1          # [s] a state stamped further ahead is refused
    # The period the gains and fault_damping are checked at (the discrete stability rule
    # in docs/controller.md): the bridge's time_step. At runtime the safety limits above
    # may only be tightened; a looser value goes here.
    control_period: 0.001          # [s]
    gravity_compensated_by_driver: false
    # ~/controller_state at 100 Hz (a 1 kHz loop): enough to watch, like the 50 Hz
    # state_publish_rate of joint_trajectory_controller; publishing it every cycle costs
    # ~57 µs a cycle, ~12 % of the lockstep rate. Experiments and tests set 1 themselves.
    state_decimation: 10
    qos_best_effort: false

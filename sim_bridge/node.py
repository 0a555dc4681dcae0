"""ROS 2 node ``sim_bridge``: the simulated arm behind a ros2_control-like topic contract.

Thin by design: it declares the parameters, validates them into a
:class:`~sim_bridge.config.BridgeConfig`, converts messages and calls
:class:`~sim_bridge.simulator.Simulator`. See docs/bridge.md for the contract.

Threads: one SingleThreadedExecutor runs every callback. In lockstep mode all stepping
happens in those callbacks (command arrival, lockstep timer). In realtime mode a
dedicated stepping thread with absolute deadlines steps the physics; it shares the
simulator and the command with the callbacks under one lock.
"""

from __future__ import annotations

import sys
import threading
import time
from array import array
from typing import TYPE_CHECKING, Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from jointctl_ros.ros.lockstep import PREFIX as LOCKSTEP_PREFIX
from jointctl_ros.ros.lockstep import answer_tag, answered_stamp
from jointctl_ros.ros.qos import LATCHED, io_qos
from jointctl_ros.ros.runner import declare_from_table, run_node
from sim_bridge.config import PARAMETERS, BridgeConfig

if TYPE_CHECKING:
    from sim_bridge.simulator import Simulator

NODE_NAME = "sim_bridge"


class SimBridge(Node):
    """The bridge node. Raises ConfigError / SimulatorError from the constructor."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.config = BridgeConfig.from_params(declare_from_table(self, PARAMETERS, "sim_bridge"))
        cfg = self.config
        # pybullet is imported only once the parameters are known to be good.
        from sim_bridge.simulator import Simulator

        self.sim: Simulator = Simulator(**cfg.simulator_kwargs())
        self._lock = threading.RLock()
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._dt_ns = round(cfg.time_step * 1e9)
        self._command = np.zeros(cfg.n)
        self._last_command_wall: float | None = None  # None: never commanded
        self._fresh = False  # a command arrived since the previous step
        self._expected_tag = ""  # answer_tag of the last published state (lockstep)
        self._answer_waiting = False  # lockstep: that answer arrived while paused
        self._timed_out = False
        self._paused = False
        self._closing = False
        self.stats = {
            "commands_received": 0,
            "commands_rejected": 0,
            "lockstep_misses": 0,
            "late_answers": 0,
            "late_commands": 0,
            "stale_commands": 0,
            "timeout_steps": 0,
            "timeouts": 0,
            "overruns": 0,
        }

        # ---- topics (relative names: remapping and namespaces work)
        io = io_qos(cfg.qos_best_effort)
        self._state_pub = self.create_publisher(JointState, "joint_states", io)
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._description_pub = self.create_publisher(String, "robot_description", LATCHED)
        self.create_subscription(
            Float64MultiArray, "effort_controller/commands", self._on_command, io
        )
        self.create_subscription(WrenchStamped, "~/apply_wrench", self._on_wrench, 10)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        self._description_pub.publish(String(data=cfg.urdf_text))

        self._state_msg = JointState()
        self._state_msg.name = list(cfg.joints)
        self._clock_msg = ClockMsg()
        self._diag_last = (time.monotonic(), 0.0)
        self._next_log = time.monotonic() + cfg.log_period
        self.create_timer(cfg.diagnostics_period, self._on_diagnostics, clock=self._wall)

        self._thread: threading.Thread | None = None
        self._lockstep_timer = None
        if cfg.mode == "lockstep":
            self._lockstep_timer = self.create_timer(
                cfg.lockstep_timeout, self._on_lockstep_timeout, clock=self._wall
            )
        self.get_logger().info(
            f"simulating {cfg.urdf_source} ({', '.join(cfg.joints)}), {cfg.mode} mode, "
            f"dt={cfg.time_step} s, timeout policy {cfg.timeout_policy}; "
            "arm held at its initial position until the first command"
        )
        self._publish_state()
        if cfg.mode == "realtime":
            self._thread = threading.Thread(target=self._realtime_loop, name="stepper", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------------ stepping
    def _now(self) -> float:
        return time.monotonic()

    def _policy_kind(self, now: float) -> str:
        """'idle' (never commanded), 'command' or 'policy' (watchdog timed out)."""
        if self._last_command_wall is None:
            return "idle"
        if now - self._last_command_wall > self.config.command_timeout:
            if not self._timed_out:
                self._timed_out = True
                self.stats["timeouts"] += 1
                self.get_logger().warning(
                    f"no valid command for {self.config.command_timeout} s: applying timeout "
                    f"policy '{self.config.timeout_policy}' from t = {self.sim.sim_time:.6f} s "
                    "until the next valid command"
                )
            return "policy"
        return "command"

    def _step(self, kind: str) -> None:
        """One physics step of the given kind, then publish. Caller holds the lock."""
        sim = self.sim
        if kind == "idle":
            sim.idle_step()
        elif kind == "policy":
            self.stats["timeout_steps"] += 1
            sim.step_timeout(self.config.timeout_policy, self.config.timeout_damping)
        else:
            sim.step(self._command)
        self._fresh = False
        self._answer_waiting = False
        self._publish_state()

    def _publish_state(self) -> None:
        # Messages are reused: building them anew costs more than the physics step.
        ns = self.sim.step_count * self._dt_ns
        sec, nanosec = divmod(ns, 1_000_000_000)
        clock = self._clock_msg.clock
        clock.sec, clock.nanosec = sec, nanosec
        self._clock_pub.publish(self._clock_msg)
        q, dq, tau = self.sim.state()
        msg = self._state_msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        self._expected_tag = answer_tag(sec, nanosec)
        msg.position = array("d", q.tobytes())
        msg.velocity = array("d", dq.tobytes())
        msg.effort = array("d", tau.tobytes())
        self._state_pub.publish(msg)

    def _on_lockstep_timeout(self) -> None:
        """No answer within lockstep_timeout: step anyway (a miss, or the policy)."""
        with self._lock:
            if self._paused or self._closing:
                return
            kind = self._policy_kind(self._now())
            if kind == "command":
                self.stats["lockstep_misses"] += 1
            self._step(kind)

    def _realtime_loop(self) -> None:
        period = self.config.time_step / self.config.real_time_factor
        deadline = time.monotonic()
        while not self._closing:
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.05:  # far behind (machine stalled): do not burst, resync
                self.stats["overruns"] += 1
                deadline = time.monotonic()
            with self._lock:
                if self._closing:
                    return
                if self._paused:
                    deadline = time.monotonic()
                    continue
                kind = self._policy_kind(time.monotonic())
                if kind == "command" and not self._fresh:
                    self.stats["late_commands"] += 1
                try:
                    self._step(kind)
                except Exception as exc:  # keep the process alive, say why
                    if self._closing or not self.context.ok():
                        return  # shutting down: the publishers are gone
                    self.get_logger().error(f"step failed: {exc}")

    # ------------------------------------------------------------------ callbacks
    def _on_command(self, msg: Float64MultiArray) -> None:
        data = np.asarray(msg.data, dtype=float)
        n = self.config.n
        if data.shape != (n,):
            self.stats["commands_rejected"] += 1
            self.get_logger().warning(
                f"rejected command on effort_controller/commands: {data.size} values, expected "
                f"{n} (one per joint: {', '.join(self.config.joints)}); last command kept",
                throttle_duration_sec=1.0,
            )
            return
        bad = np.flatnonzero(~np.isfinite(data))
        if bad.size:
            self.stats["commands_rejected"] += 1
            self.get_logger().warning(
                f"rejected command on effort_controller/commands: non-finite value "
                f"{data[bad[0]]} for joint {self.config.joints[bad[0]]}; last command kept",
                throttle_duration_sec=1.0,
            )
            return
        with self._lock:
            if self._lockstep_timer is None and self._is_stale(msg):
                return
            self._command = data
            self._last_command_wall = self._now()
            self._fresh = True
            self.stats["commands_received"] += 1
            if self._timed_out:
                self._timed_out = False
                self.get_logger().info(
                    f"valid command received: torque control resumed at t = "
                    f"{self.sim.sim_time:.6f} s"
                )
            if self._lockstep_timer is not None and not self._closing:
                if not self._answers_last_state(msg):
                    # A late answer to an earlier state: it becomes the held command,
                    # but the step waits for the answer to the state just published.
                    self.stats["late_answers"] += 1
                    return
                if self._paused:
                    self._answer_waiting = True  # step with it as soon as we resume
                    return
                self._step("command")
                self._lockstep_timer.reset()

    def _answers_last_state(self, msg: Float64MultiArray) -> bool:
        """True if ``msg`` answers the last published state (see jointctl_ros.ros.lockstep).

        An untagged command (a controller that does not label its answers) counts as the
        answer to the last state, the plain "first command after the state" rule.
        """
        dims = msg.layout.dim
        if not dims or not dims[0].label.startswith(LOCKSTEP_PREFIX):
            return True
        return bool(dims[0].label == self._expected_tag)

    def _is_stale(self, msg: Float64MultiArray) -> bool:
        """Real time: True (counted, warned) if a tagged command answers a state older than
        ``command_timeout`` or one never published. Caller holds the lock.

        The watchdog times the arrival of commands, but arrival is when the executor reads
        one: a starved bridge works through its queue late, and a killed controller's
        queued commands would otherwise keep the arm under torque control after its death
        (seen once: 3 s). The tag says how old a command really is, in simulated time.
        """
        dims = msg.layout.dim
        if not dims or dims[0].label == self._expected_tag:
            return False  # untagged, or the answer to the latest state (the usual case)
        answered = answered_stamp(dims[0].label)
        if answered is None:
            return False  # not a tag of ours: judged like an untagged command
        now = self.sim.sim_time
        age = (now - answered) / self.config.real_time_factor
        if -1e-9 <= age <= self.config.command_timeout:  # tolerance: float stamps
            return False
        self.stats["stale_commands"] += 1
        why = (
            f"it answers the state of t = {answered:.6f} s, {age:.3f} s old "
            f"(command_timeout {self.config.command_timeout} s)"
            if age > 0
            else f"it answers t = {answered:.6f} s, a state not yet published (now {now:.6f} s)"
        )
        self.get_logger().warning(
            f"ignored a stale command on effort_controller/commands: {why}; the watchdog "
            "keeps counting",
            throttle_duration_sec=1.0,
        )
        return True

    def _on_wrench(self, msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        force, torque = (f.x, f.y, f.z), (t.x, t.y, t.z)
        link = msg.header.frame_id
        if link not in self.sim.link_names:
            self.get_logger().warning(
                f"apply_wrench ignored: unknown link {link!r} in header.frame_id "
                f"(links: {', '.join(self.sim.link_names)})",
                throttle_duration_sec=1.0,
            )
            return
        if not np.all(np.isfinite(np.r_[force, torque])):
            self.get_logger().warning(
                "apply_wrench ignored: non-finite value", throttle_duration_sec=1.0
            )
            return
        with self._lock:
            self.sim.set_wrench(link, force, torque)
        if any(force) or any(torque):
            self.get_logger().info(f"wrench on {link}: force {force} N, torque {torque} Nm")
        else:
            self.get_logger().info(f"wrench on {link} cleared")

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self.sim.reset()
            if self._lockstep_timer is not None and not self._paused:
                # The reset state gets a stamp of its own: the controller refuses a
                # repeated stamp, and an answer in flight for the old pose must count
                # as late, not as the answer to the new one.
                self.sim.idle_step()
                self._answer_waiting = False
                self._publish_state()  # answer this one next
                self._lockstep_timer.reset()
            # Lockstep: the stamp of the reset state just published; real time: the
            # simulated time of the reset, the next state follows one step later.
            stamp = self.sim.step_count * self._dt_ns * 1e-9
        response.success = True
        # The stamp lets a client that reads joint_states late find the reset state.
        response.message = f"reset to the initial positions at zero velocity at t = {stamp:.6f} s"
        self.get_logger().info(response.message)
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        with self._lock:
            was = self._paused
            self._paused = bool(request.data)
            if was and not self._paused:
                if self._last_command_wall is not None:  # the pause is not a timeout
                    self._last_command_wall = self._now()
                if self._lockstep_timer is not None:
                    # The last state is still the one to answer: step at once if its
                    # answer came during the pause, else keep waiting for it.
                    if self._answer_waiting:
                        self._step("command")
                    self._lockstep_timer.reset()
        response.success = True
        response.message = "paused" if self._paused else "running"
        self.get_logger().info(f"simulation {response.message}")
        return response

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self) -> dict[str, Any]:
        now = time.monotonic()
        with self._lock:
            wall0, sim0 = self._diag_last
            sim_time = self.sim.sim_time
            rtf = (sim_time - sim0) / (now - wall0) if now > wall0 else 0.0
            self._diag_last = (now, sim_time)
            return {
                "mode": self.config.mode,
                "steps": self.sim.step_count,
                "sim_time": round(sim_time, 6),
                "real_time_factor": round(rtf, 4),
                **self.stats,
                "timeout_active": self._timed_out,
                "timeout_policy": self.config.timeout_policy,
                "commanded": self._last_command_wall is not None,
                "paused": self._paused,
                "braked": self.sim.braked,
            }

    def _on_diagnostics(self) -> None:
        d = self.diagnostics()
        status = DiagnosticStatus()
        status.name = f"{self.get_fully_qualified_name()}: simulation"
        status.hardware_id = self.config.urdf_source
        if d["timeout_active"]:
            status.level, status.message = DiagnosticStatus.WARN, "command timeout"
        elif d["paused"]:
            status.level, status.message = DiagnosticStatus.OK, "paused"
        elif not d["commanded"]:
            status.level, status.message = DiagnosticStatus.OK, "waiting for the first command"
        else:
            status.level, status.message = DiagnosticStatus.OK, "running"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in d.items()]
        array = DiagnosticArray()
        ns = d["steps"] * self._dt_ns
        array.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        array.status = [status]
        self._diag_pub.publish(array)
        if time.monotonic() >= self._next_log:
            self._next_log += self.config.log_period
            self.get_logger().info(
                f"{status.message}: steps={d['steps']} sim_time={d['sim_time']:.3f} s "
                f"rtf={d['real_time_factor']:.2f} misses={d['lockstep_misses']} "
                f"late={d['late_commands']} stale={d['stale_commands']} "
                f"rejected={d['commands_rejected']} "
                f"timeouts={d['timeouts']}"
            )

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self) -> None:
        with self._lock:
            self._closing = True
        if self._thread is not None:
            self._thread.join(2.0)
        with self._lock:
            self.sim.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``sim_bridge`` / ``python -m sim_bridge.node``; returns the exit code."""
    from sim_bridge.urdf import UrdfError

    # SimulatorError is a ValueError
    cannot_start = ((ValueError, UrdfError), "cannot start the simulation: ")
    return run_node(SimBridge, NODE_NAME, args, startup_errors=[cannot_start])


if __name__ == "__main__":
    sys.exit(main())

"""The simulator node (with sprbm_sim/ros/common.py, the package's only rclpy imports).

simulator: owns the plant. Publishes step k's sensor readings (the bus's navigation state, then
each subsystem's own sensors on its own topic, sprbm_sim.sensors), the ground-truth mechanism
state (for the recorder, the markers and the reports; no decentralized controller reads it) and
/clock, then waits for that step's motor torques and bus wrench (lockstep: the run is
deterministic however fast the machine is) and integrates one step. A
command later than `command_timeout` (wall seconds) triggers the safe policy: every motor at zero
torque for that step, the bus wrench kept if it arrived (else zero); the fault goes to
/diagnostics and the run goes on. A command for an older step is discarded and counted.
"""
from __future__ import annotations

import os
import sys
import time
from array import array

import numpy as np

from .common import (LATCHED_QOS, Diagnostics, Loan, ManagedNode, Ports, as_sequence, declare,  # noqa: I001
                     declare_scenario, figures, finite, spin_node, stamp_of, steady_timer, wanted, wrench_of)

from rosgraph_msgs.msg import Clock  # noqa: E402

from . import topics as T  # noqa: E402
from .robot_state import RobotStatePublisher  # noqa: E402

# -- the simulator ---------------------------------------------------------------------------

class SimulatorNode(ManagedNode):
    """Owns the plant; lockstep with the controllers (module docstring). A managed node: inactive,
    it pauses between steps (its step's commands are kept), and goes on when activated again."""

    handshake = False                   # it waits for the others' handshakes, and says none itself
    takes_inputs_inactive = True
    logs_ticks = False                  # tick_log: the applied commands' steps instead (_write_stats)

    def __init__(self, name="simulator", **overrides):
        from rclpy.task import Future
        self.done = Future()            # completed when the run ends (executors wait on it)
        self._finished = False
        self.exit_code = 0
        self.started = False
        super().__init__(name, overrides)

    def configure(self):
        import sprbm_sim as ss
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sprbm_interfaces.msg import ContactState, MechanismState, MotorTorques
        from sprbm_sim import contact
        self.dt = declare(self, "dt", 1e-3, lambda x: x > 0, "a positive step in seconds",
                          description="the plant's integration step and the control period, s")
        self.duration = declare(self, "duration", 20.0, lambda x: x > 0, "positive seconds",
                                description="the scenario's simulated length, s")
        self.timeout = declare(self, "command_timeout", 2.0, None, description="wall seconds the simulator waits for a "
                               "step's motor torques before it applies the safe policy (zero torque)",
                               bounds=(1e-3, 3600.0), on_set=lambda v: setattr(self, "timeout", v))
        self.expected = declare(self, "expected_nodes", [""], None,
                                description="the graph's node names the simulator waits for before its first step "
                                "(empty: those the allocator announces on graph_nodes, and the recorder with "
                                "record:=true)")
        self.model_file = declare(self, "model_file", "", lambda p: p == "" or os.path.isfile(p), "no such file",
                                  description="the robot's model file (empty: the package's sprbm.yaml)")
        self.marker_rate = declare(self, "marker_rate", 50.0, None, "Hz of simulated time, 0 = off",
                                   description="rate of the visualization markers", bounds=(0.0, 1e6))
        self.stats_file = declare(self, "stats_file", "", None,
                                  description="a JSON file for the run's timing figures at the end (empty: none)")
        self.history_file = declare(self, "history_file", "", None, description="an .npz file for the run's "
                                    "history at the end: per step the configuration q, the commands applied and "
                                    "(free-running) their age (empty: none)")
        self.progress_every = declare(self, "progress_every", 5.0, None, "0 = none",
                                      description="wall seconds between progress lines", bounds=(0.0, 3600.0),
                                      on_set=lambda v: setattr(self, "progress_every", v))
        self.expected = [e for e in self.expected if e]
        self.model = ss.load_model(self.model_file or None)
        self.sc = declare_scenario(self, self.dt, self.duration)
        q0 = self.sc.start_configuration(self.model)
        self.layout = ss.warm_up(self.model, q0, self.dt, self.sc.disturbance)    # the kernels, before the handshake
        # a capture (stage 3, or a capture file): the target and the contact beside the robot,
        # the plant's step contact.capture_step_kernel's, as offline (closed_loop.capture_plant)
        self.scene = None
        capture = contact.scenario_capture(self.model, self.sc)
        if capture is not None:
            contact.warm_up(self.model, q0, self.dt)
            self.scene = contact.CaptureScene(self.model, q0, capture[0], capture[1])
        self.plant = ss.Plant(self.model, q0) if self.scene is None else self.scene.plant
        self.k = 0
        self.n_steps = int(round(self.duration / self.dt))
        from sprbm_interfaces.msg import SubsystemSensors
        self.readings = self.layout.empty()
        self.diag = Diagnostics(self)
        # the simulator sets the step itself (publish_step) and takes that step's commands only
        self.ports = io = Ports(self, opens=(), ahead=0, stale="stale command")
        self.pub_clock = io.output(Clock, T.CLOCK)
        self.pub_bus = io.output(Odometry, T.BUS_STATE)
        self.loan_bus = Loan(self.pub_bus, Odometry, frame_id="world", child_frame_id=self.model.body_names[0])
        self.pub_sensors, self.loan_sensors = [], []
        for sub in self.layout.subsystems:
            pub = io.output(SubsystemSensors, T.sensors(sub.joint))
            self.pub_sensors.append(pub)
            self.loan_sensors.append(Loan(pub, SubsystemSensors, init=_sensor_names(sub), subsystem=sub.joint,
                                          spherical=[sub.joint_names[k] for k in sub.spherical],
                                          ft_sensors=list(sub.cuts)))
        # per subsystem, the byte ranges of its message's fields in the stacked readings: the
        # reading layout is the message's (joints, then the spherical ones; sprbm_sim.subsystem)
        lay, f8 = self.layout, 8
        self.sensor_slices = [(f8 * lay.q_off[s], f8 * (lay.q_off[s] + lay.n_joints[s]), f8 * lay.q_off[s + 1],
                               f8 * lay.v_off[s], f8 * (lay.v_off[s] + lay.n_joints[s]), f8 * lay.v_off[s + 1],
                               f8 * 6 * lay.e_off[s], f8 * 6 * lay.e_off[s + 1]) for s in range(len(lay.subsystems))]
        self.pub_mech = io.output(MechanismState, T.MECHANISM)
        self.loan_mech = Loan(self.pub_mech, MechanismState)
        if self.scene is not None:          # the target and the contact: ground truth
            self.pub_target = io.output(Odometry, T.TARGET_STATE)
            self.loan_target = Loan(self.pub_target, Odometry, frame_id="world", child_frame_id="target")
            self.pub_contact = io.output(ContactState, T.CONTACT)
            self.loan_contact = Loan(self.pub_contact, ContactState, frame_id="world",
                                     body=[self.model.body_names[i] for i in self.scene.cm.body])
        io.input(MotorTorques, T.MOTOR_TORQUES, self._read_torques, "u_M", "motor torques")
        io.input(WrenchStamped, T.BUS_WRENCH, self._read_bus_wrench, "u_b", "bus wrench")
        from std_msgs.msg import String
        self.sub_ready = self.create_subscription(String, T.READY, self._on_ready, LATCHED_QOS)
        # the graph's nodes: given, or announced by the allocator, which knows them from the
        # controller's kind and the topology (sprbm_control/graph.py); until then and until all are
        # ready, the simulator says what it waits for
        self.announced = bool(self.expected)
        self.sub_graph = self.create_subscription(String, T.GRAPH, self._on_graph, LATCHED_QOS)
        self.t_waiting = time.monotonic()
        self.ready_nodes = set()
        self.t_last_ready = 0.0
        self.started = False
        self.t_published = None
        self.robot = RobotStatePublisher(self, self.model, declare(self, "frame_prefix", "", None, description=
                                         "a prefix of every TF frame (two robots in one TF tree), as robot_state_publisher's"))
        self.markers = None
        if self.marker_rate > 0:
            try:
                from .markers import MarkerPublisher
                self.markers = MarkerPublisher(self, self.model, self.marker_rate, self.dt)
            except ImportError:
                self.markers = None
        # per step, preallocated (a long run's memory stays flat, docs/faults.md "Soak"): the wall
        # time from publishing its sensors to its last command, and the commands applied
        nm = len(self.model.motors)
        self.step_wall = np.full(self.n_steps + 1, np.nan)
        self.applied = np.full((self.n_steps + 1, nm + 6), np.nan)
        self.command_age = np.full(self.n_steps + 1, -1, dtype=np.int64)     # realtime: steps, -1 none (fresh)
        # realtime: the steps of the commands applied (-1: none, or past command_timeout), for tick_log
        self.command_step = np.full((self.n_steps + 1, 2), -1, dtype=np.int64)
        self.t_rt0 = self.t_paused = None       # realtime: the steps' time origin; when it paused
        # the configurations, for history_file only (a 20 s run's are ~5 MB)
        self.q_history = np.full((self.n_steps + 1, self.model.nq), np.nan) if self.history_file else None
        self.late_steps = 0
        self.n_done = 0
        self.timer = steady_timer(self, 0.01, self._tick)

    @property
    def finished(self):
        return self._finished

    @finished.setter
    def finished(self, value):
        self._finished = bool(value)
        if value and getattr(self, "t_end", None) is None:
            self.t_end = time.monotonic()       # the run's wall time stops here (stats)
        if value and not self.done.done():
            self.done.set_result(True)

    # -- lockstep -------------------------------------------------------------------------
    # after the last node said ready, this long without another before step 0: a node that joins
    # late (started by hand) has discovered its peers' writers, but their writers may not have
    # matched its readers yet, and a volatile writer drops what it sends before (measured: step
    # 0's torques lost once in a shuffled start)
    SETTLE_S = 0.5

    def _on_ready(self, msg):
        if msg.data not in self.ready_nodes:
            self.t_last_ready = time.monotonic()
        self.ready_nodes.add(msg.data)

    def _on_graph(self, msg):
        if self.announced:
            return
        from .common import recording
        self.expected = [n for n in msg.data.split(",") if n] + (["recorder"] if recording(self) else [])
        self.announced = True
        self.get_logger().info(f"the graph's nodes (announced by the allocator): {', '.join(self.expected)}")

    def _waiting(self):
        """Every 3 s before the start: which nodes the simulator still waits for."""
        if time.monotonic() - self.t_waiting < 3.0:
            return
        self.t_waiting = time.monotonic()
        if not self.announced:
            self.get_logger().info(f"waiting for the allocator's list of the graph's nodes ({self.resolve_topic_name(T.GRAPH)})")
        else:
            missing = sorted(set(self.expected) - self.ready_nodes)
            self.get_logger().info(f"waiting for {', '.join(missing)}" if missing else
                                   "all nodes ready; waiting for their subscriptions to match")

    def on_activated(self):
        if not self.started or self.finished:
            return
        if self.realtime:                       # resumed: the wall clock's steps go on from where they paused
            if self.t_rt0 is not None and self.t_paused is not None:
                self.t_rt0 += time.monotonic() - self.t_paused
            return
        self.t_published = time.monotonic()     # resumed: the step's command timeout starts again
        self.update()

    def on_deactivated(self):
        self.t_paused = time.monotonic()

    def _tick(self):
        if not self.active:
            return
        if not self.started:
            # the graph's nodes known and ready, and every reader the graph shows on an input topic
            # matched by our writer too (a reader can discover the writer before the writer matches
            # it, and a volatile writer would drop the first steps)
            inputs = [self.pub_bus, self.pub_mech] + self.pub_sensors
            if self.announced and set(self.expected) <= self.ready_nodes and \
                    time.monotonic() - self.t_last_ready >= self.SETTLE_S and \
                    all(p.get_subscription_count() >= self.count_subscribers(p.topic_name) for p in inputs) and \
                    self.count_publishers(self.resolve_topic_name(T.MOTOR_TORQUES)) > 0:
                self.started = True
                self.t_start = self.t_progress = time.monotonic()
                self.t_start_unix = time.time()         # the bench's start-up figure
                self.get_logger().info(f"all of {sorted(self.expected)} ready: starting (command timeout "
                                       f"{self.timeout:g} s)")
                self.publish_step()
            else:
                self._waiting()
            return
        if self.finished or self.t_published is None:
            return
        if self.progress_every and time.monotonic() - self.t_progress >= self.progress_every:
            self.t_progress = time.monotonic()
            self.get_logger().info(self.progress())
        if not self.realtime and time.monotonic() - self.t_published > self.timeout:
            d = self.ports.step.data
            missing = [n for n, key in (("motor torques", "u_M"), ("bus wrench", "u_b")) if key not in d]
            self.diag.report("command timeout", f"step {self.k}: no {' and no '.join(missing)} after "
                             f"{self.timeout:g} s; safe policy: motors at zero torque"
                             + (", bus wrench kept" if "u_b" in d else ", bus wrench zero"),
                             level=2, stamp=stamp_of(self.k, self.dt))
            d["u_M"] = np.zeros(len(self.model.motors))
            d.setdefault("u_b", np.zeros(6))
            self.update()

    def _read_torques(self, msg):
        ok = finite(msg.torque, sizes=(len(self.model.motors),))
        return int(msg.step), (np.array(msg.torque, dtype=float) if ok else None)

    def _read_bus_wrench(self, msg):
        return wrench_of(msg, self.dt)

    def update(self):
        """Step k once its motor torques and bus wrench are both in."""
        d = self.ports.step.data
        if self.active and not self.realtime and "u_M" in d and "u_b" in d:
            self._integrate(d["u_M"], d["u_b"])

    def tick(self):
        """realtime: the plant on the wall clock. Every step due by now (step k at k dt after the
        first tick after the start, counted from half a period before it, so that the ticks fall
        between the steps' instants and their jitter moves none) is integrated with the newest
        commands, held from step to step; a motor command older than command_timeout (wall seconds
        since it arrived) gives way to the safe policy, zero torque (counted), and so does an old
        bus wrench. Then the newest step's sensors go out. A tick that integrates more than one
        step is catching up: the extra steps are counted late. Returns the applied command's age
        (TickTimer's input age)."""
        if not self.started or self.finished:
            return None
        if self.t_rt0 is None:                  # the free-running clock starts here (the run's wall time too)
            now = time.monotonic()
            self.first_tick_lag = now - self.t_start
            self.t_rt0, self.t_start = now - 0.5 * self.dt, now
        due = min(self.n_steps + 1, int((time.monotonic() - self.t_rt0) / self.dt))
        n = 0
        while self.k < due and not self.finished:
            self._integrate(*self._newest_commands(), publish=False)
            n += 1
        if n > 1:
            self.late_steps += n - 1
            self.diag.count("late step", n - 1)
        if n and not self.finished:
            self.publish_step()
        age = int(self.command_age[self.n_done - 1]) if n else -1
        return age if age >= 0 else None

    def _newest_commands(self):
        """realtime: (u_M, u_b) for this step, the newest received or the safe policy's; records the
        motor command's age in steps (-1: none yet, or past command_timeout)."""
        inp, now = self.ports.step, time.monotonic()
        fresh = lambda key: key in inp.data and now - inp.t[key] <= self.timeout    # noqa: E731
        if fresh("u_M"):
            self.command_age[self.n_done] = self.k - inp.steps["u_M"]
            self.command_step[self.n_done, 0] = inp.steps["u_M"]
        elif "u_M" in inp.data:
            self.diag.count("command timeout")
        if fresh("u_b"):
            self.command_step[self.n_done, 1] = inp.steps["u_b"]
        u_M = inp.data["u_M"] if fresh("u_M") else np.zeros(len(self.model.motors))
        return u_M, (inp.data["u_b"] if fresh("u_b") else np.zeros(6))

    def _integrate(self, u_M, u_b, publish=True):
        """One cycle: integrate step k with its commands, then publish step k+1 (or finish)."""
        import sprbm_sim as ss
        nm = len(u_M)
        self.step_wall[self.n_done] = time.monotonic() - self.t_published
        self.applied[self.n_done, :nm], self.applied[self.n_done, nm:] = u_M, u_b
        if self.q_history is not None:
            self.q_history[self.n_done] = self.plant.q
        self.n_done += 1
        if self.k >= self.n_steps:          # the last state's commands are recorded, not applied
            self.finished = True
            self._write_stats()
            return
        try:
            (self.plant if self.scene is None else self.scene).step(self.dt, u_M, u_b, disturbance=self.sc.disturbance)
        except ss.SimulationError as exc:
            self.diag.report("plant failure", str(exc), level=2)
            self.get_logger().error(str(exc))
            self.finished, self.exit_code = True, 1
            self._write_stats()                 # how far it got, and the tick log's record
            return
        self.k += 1
        if publish:
            self.publish_step()

    @property
    def history(self):
        """[(k, u_M, u_b)] of the steps run so far."""
        nm = len(self.model.motors)
        return [(k, self.applied[k, :nm], self.applied[k, nm:]) for k in range(self.n_done)]

    def stats(self):
        """Real-time factor and per-step latency (publish of step k to its last command)."""
        end = getattr(self, "t_end", None) or time.monotonic()
        wall = end - getattr(self, "t_start", end)
        lat = self.step_wall[:self.n_done] * 1e3
        return dict(steps=self.n_done, sim_time_s=self.k * self.dt, wall_s=wall,
                    rtf=(self.k * self.dt / wall) if wall > 0 else float("nan"),
                    step_p50_ms=float(np.percentile(lat, 50)) if len(lat) else float("nan"),
                    step_p99_ms=float(np.percentile(lat, 99)) if len(lat) else float("nan"),
                    step_p999_ms=float(np.percentile(lat, 99.9)) if len(lat) else float("nan"),
                    step_max_ms=float(lat.max()) if len(lat) else float("nan"),
                    timeouts=self.diag.counts.get("command timeout", 0),
                    started_unix=getattr(self, "t_start_unix", None), interrupted=getattr(self, "interrupted", False),
                    **(self._realtime_stats() if self.realtime else {}))

    def _realtime_stats(self):
        """The free-running run's figures: the motor command's age when applied (steps: the step
        integrated minus the newest sensor step among the joint torques it was allocated from),
        the steps without a fresh command (none yet, or past command_timeout), the late steps, and
        the simulator's own ticks."""
        age = self.command_age[:self.n_done]
        got = age[age >= 0]
        out = dict(mode="realtime", no_command_steps=int((age < 0).sum()), late_steps=int(self.late_steps),
                   first_tick_lag_ms=1e3 * getattr(self, "first_tick_lag", float("nan")),
                   command_age_p50=float(np.percentile(got, 50)) if len(got) else float("nan"),
                   command_age_p99=float(np.percentile(got, 99)) if len(got) else float("nan"),
                   command_age_max=int(got.max()) if len(got) else -1)
        if self.ticks is not None:
            out.update({f"tick_{k}": v for k, v in self.ticks.summary().items()})
        return out

    def progress(self):
        """One line: simulated time, real-time factor, ETA, timeouts so far (start_graph.sh
        shows the latest one while the run goes on)."""
        wall = time.monotonic() - self.t_start
        t = self.k * self.dt
        rtf = t / wall if wall > 0 else 0.0
        eta = f"{(self.duration - t) / rtf:.0f} s" if rtf > 0 else "?"
        return (f"progress: t {t:.2f} / {self.duration:g} s, real-time factor {rtf:.3f}, ETA {eta}, "
                f"timeouts {self.diag.counts.get('command timeout', 0)}")

    def close(self):
        """On SIGINT/SIGTERM before the end (spin_node calls this): the stats so far, marked
        interrupted, so that a run stopped by a fault still says how far it got."""
        if self.started and not self.finished:
            self.interrupted = True
            self._write_stats()

    def _write_stats(self):
        st = self.stats()
        self.get_logger().info("stats: " + figures(st))
        if self.stats_file:
            import json
            with open(self.stats_file, "w") as fh:
                json.dump(st, fh)
        n, nm = self.n_done, len(self.model.motors)
        if self.realtime and self.tick_log:     # the applied commands' steps: what the delay model replays
            from sprbm_sim.ticklog import write_simulator_log
            write_simulator_log(self.tick_log, u_M_step=self.command_step[:n, 0], u_b_step=self.command_step[:n, 1],
                                u_M=self.applied[:n, :nm], u_b=self.applied[:n, nm:], last_step=self.k)
        if self.history_file:
            np.savez(self.history_file, dt=self.dt, q=self.q_history[:n], u_M=self.applied[:n, :nm],
                     u_b=self.applied[:n, nm:], command_age=self.command_age[:n])

    def publish_step(self):
        """Step k's sensors, the controllers' inputs first (each publish costs ~100 us of DDS work
        between processes, and whatever goes before an input lengthens every step's critical
        path): the bus's navigation state, then each subsystem's own sensors, root first; then
        the ground truth and /clock, which no controller in the graph needs to start."""
        p = self.plant
        st = stamp_of(self.k, self.dt)
        if not self.realtime:
            self.ports.step.start(self.k)
        self.t_published = time.monotonic()
        r = self.layout.read(p, self.readings)
        if wanted(self.pub_bus):
            od = self.loan_bus.take()
            od.header.stamp = st
            pos, ori = od.pose.pose.position, od.pose.pose.orientation
            lin, ang = od.twist.twist.linear, od.twist.twist.angular
            (pos.x, pos.y, pos.z, ori.w, ori.x, ori.y, ori.z) = r.bus_q.tolist()
            (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z) = r.bus_v.tolist()
            self.pub_bus.publish(od)
        qb, vb, fb = r.q.tobytes(), r.v.tobytes(), r.ft.tobytes()     # each field: a slice of these
        for pub, loan, (q0, qn, q1, v0, vn, v1, f0, f1) in zip(self.pub_sensors, self.loan_sensors, self.sensor_slices):
            if not wanted(pub):
                continue
            m = loan.take()
            m.header.stamp, m.step = st, self.k
            js = m.joints
            js.header.stamp, js.position, js.velocity = st, array("d", qb[q0:qn]), array("d", vb[v0:vn])
            m.orientation, m.angular_velocity = array("d", qb[qn:q1]), array("d", vb[vn:v1])
            m.ft = array("d", fb[f0:f1])
            pub.publish(m)
        if wanted(self.pub_mech):
            ms = self.loan_mech.take()
            ms.header.stamp, ms.step, ms.q, ms.v = st, self.k, as_sequence(p.q), as_sequence(p.ws.v)
            self.pub_mech.publish(ms)
        if self.scene is not None:
            self._publish_capture(st)
        if wanted(self.pub_clock):
            self.pub_clock.publish(Clock(clock=st))
        self.robot.publish(p.q, p.ws.v, st)
        if self.markers is not None:
            self.markers.maybe_publish(self.k, p.q, st, self.scene)

    def _publish_capture(self, st):
        """The target's state (its pose, its twist in its own frame, as Odometry's child frame
        has it) and each capsule's contact (ContactState), at step k: the ground truth."""
        from sprbm_sim.spatial import quat_to_rot
        y, cd = self.scene.y, self.scene.cd
        if wanted(self.pub_target):
            od = self.loan_target.take()
            od.header.stamp = st
            pos, ori = od.pose.pose.position, od.pose.pose.orientation
            lin, ang = od.twist.twist.linear, od.twist.twist.angular
            (pos.x, pos.y, pos.z, ori.w, ori.x, ori.y, ori.z) = y[:7].tolist()
            (lin.x, lin.y, lin.z) = (quat_to_rot(y[3:7]).T @ y[7:10]).tolist()
            (ang.x, ang.y, ang.z) = y[10:13].tolist()
            self.pub_target.publish(od)
        if wanted(self.pub_contact):
            m = self.loan_contact.take()
            m.header.stamp, m.step = st, self.k
            m.depth, m.point, m.force = as_sequence(cd.depth), as_sequence(cd.point.ravel()), as_sequence(cd.force.ravel())
            m.generalized_force = as_sequence(cd.tau_c)
            self.pub_contact.publish(m)


def _sensor_names(sub):
    """Loan init of a subsystem's SubsystemSensors: its JointState's names (revolute joints, then
    the C-motor encoders of its cuts)."""
    names = [sub.joint_names[k] for k in sub.revolute] + list(sub.cuts)

    def init(msg):
        msg.joints.name = names
    return init


def main(args=None):
    return spin_node(lambda: SimulatorNode(), args)


if __name__ == "__main__":
    sys.exit(main())

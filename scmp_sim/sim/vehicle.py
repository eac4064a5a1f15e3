"""``SimVehicle``: the :class:`scmp_sim.vehicle.Vehicle` protocol flown in PyBullet.

One physics client (240 Hz, never real time) holds the M100 URDF, the ground and the city as a
few merged static meshes; the scene's render clients draw the camera frames. Each physics step:
read the state, run the cascaded controller, lag the rotors and apply thrust, torque and drag
(``dynamics``), move the gimbal at its rate limit, step, then check contacts: touching a
building, or the ground outside take-off and landing (or hard), is a crash event; after a crash
every command raises :class:`VehicleError`.

Integrators (``integrator=``): ``'bullet'`` runs the loop above at every step, PyBullet
integrating the body (about 20x real time: the Python per step dominates). ``'compiled'``
(the default) does the same near the ground, where contacts matter, and in free flight (more than
``KERNEL_CLEARANCE_M`` above the ground) hands the loop to ``fastloop.fly``: the same
controller, rotor model and forces, and a rigid-body integration of the same mass and inertia
(read from PyBullet), compiled, ``KERNEL_SYNC_STEPS`` physics steps at a time. After each batch
the body's pose and velocity are written back to PyBullet and PyBullet's collision detection
runs against the city, so a building is hit at most one batch (17 ms at 240 Hz) after contact;
crashes and everything after them are PyBullet's again. tests/test_sim_vehicle.py checks that
both integrators fly the same legs to within centimetres.

Commands block, stepping the simulation, until done or ``timeout_s`` of simulated time.

Imports: numpy, pybullet, :mod:`scmp_sim.vehicle` (the protocol, the camera-mode table),
:mod:`scmp_sim.world` (city, grid, meshes) and this package's fastloop, airframe, clearance,
camera (the renderer), controller, dynamics, gimbal, render_backend (``quiet_native_output``),
render_split (a frame's rows shared with a helper process) and scene; :mod:`scmp_sim.threads`.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
import pybullet as p

from .. import threads
from ..vehicle import CameraFrame, Listeners, VehicleError, VehicleEvent, VehicleState, fly_to_cell
from ..vehicle.camera_modes import body_relative_yaw_deg, camera_mode
from ..world.city import City
from ..world.grid import GridMap
from ..world.mesh import build_meshes
from . import fastloop as fl
from .airframe import ASSETS, GRAVITY, Airframe, load_airframe
from .clearance import ClearanceMap, clearance_map
from .camera import Renderer, camera_intrinsics
from .controller import FlightController
from .dynamics import RotorDynamics, Wind, configure_body, read_state
from .gimbal import Gimbal
from .render_backend import quiet_native_output
from .render_split import SplitRender, replica_of
from .scene import CityScene

URDF = ASSETS / "m100_flight.urdf"  # the airframe without gimbal links: the gimbal is kinematic
KERNEL_CLEARANCE_M = 1.0   # free flight (compiled loop) above this height of the landing gear, m
KERNEL_SYNC_STEPS = 4      # steps per compiled batch near a building = collision-check period (60 Hz)
KERNEL_FREE_STEPS = 24     # steps per compiled batch clear of every building (0.1 s)
CLEARANCE_MARGIN_M = 1.5   # horizontal margin of the clearance map (airframe radius 0.49 m + slack)


class SimVehicle:
    """The simulated M100 over ``city``.

    city, mesh_set: the world's City and its built meshes (scmp_sim.world.mesh.build_meshes);
    grid: the world's GridMap, for :meth:`goto_cell`; start: ENU (x, y) where it stands on the
    ground at t = 0 (default: the centre of the grid's start column, or the origin);
    cruise_speed: m/s for :meth:`goto` when no speed is given; wind: a dynamics.Wind;
    renderer: 'auto' | 'tiny' | 'egl'; resolution: camera frame size (default params);
    control_hz: controller rate (default the physics rate, 240 Hz; a divisor such as 60 runs
    PyBullet's substeps under one control step: faster, less accurate; 'bullet' integrator only);
    integrator: 'compiled' (default) or 'bullet', see the module docstring; split_render: render
    each camera frame with a helper process (:mod:`scmp_sim.sim.render_split`), None (default):
    where the process's thread policy gives it more than one core (:mod:`scmp_sim.threads`) and
    the city look renders on TinyRenderer.
    """

    def __init__(self, city: City, mesh_set, grid: GridMap | None = None, start: Sequence[float] | None = None,
                 cruise_speed: float = 5.0, airframe: Airframe | None = None, wind: Wind | None = None,
                 renderer: str | None = None, resolution: tuple[int, int] | None = None,
                 start_cell: Sequence[int] | None = None, control_hz: int | None = None,
                 integrator: str = "compiled", split_render: bool | None = None) -> None:
        self.airframe = airframe or load_airframe()
        self.grid = grid
        self.cruise_speed = float(cruise_speed)
        physics_hz = int(self.airframe.controller.physics_hz)
        control_hz = int(control_hz or physics_hz)
        if control_hz < 1 or physics_hz % control_hz:
            raise VehicleError(f"control_hz must divide the physics rate {physics_hz} Hz, got {control_hz}")
        if integrator not in ("compiled", "bullet"):
            raise VehicleError(f"integrator must be 'compiled' or 'bullet', got {integrator!r}")
        self.integrator = integrator if control_hz == physics_hz else "bullet"
        # The controller, motor lag and forces run at control_hz; PyBullet integrates at
        # physics_hz, holding the forces over its substeps (numSubSteps).
        self.dt = 1.0 / control_hz
        self.physics_dt = 1.0 / physics_hz
        self.client = p.connect(p.DIRECT)
        c = self.client
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=physics_hz // control_hz,
                                    physicsClientId=c)
        self.scene = CityScene(city, mesh_set, c)
        if start is None:
            if grid is not None and start_cell is not None:
                start = grid.cell_centre_local(start_cell)[:2]
            else:
                start = (0.0, 0.0)
        z0 = self.airframe.body.landing_gear_height_m + 0.01
        # The flight URDF is one rigid body once its fixed rotor frames merge into the base (the
        # dynamics applies thrust at the rotor positions from params.toml): over the Portland
        # scene it steps ~2.5x faster than the full model with its gimbal joints.
        with quiet_native_output():  # PyBullet prints each merge
            self.body = p.loadURDF(str(URDF), [float(start[0]), float(start[1]), z0], [0, 0, 0, 1],
                                   flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_MERGE_FIXED_LINKS,
                                   physicsClientId=c)
        configure_body(c, self.body)
        self._joints = {p.getJointInfo(self.body, j, physicsClientId=c)[1].decode(): j
                        for j in range(p.getNumJoints(self.body, physicsClientId=c))}
        self.rotors = RotorDynamics(self.airframe)
        self.controller = FlightController(self.airframe)
        self.gimbal = Gimbal(self.airframe)
        self.wind = wind
        self.renderer = Renderer(renderer)
        if split_render is None:
            split_render = threads.POLICY is not None and threads.POLICY.parallel
        if split_render and self.renderer.name == "tiny" and self.scene.look == "city":
            self.renderer.split = SplitRender(replica_of(self.scene, self.renderer))
        self.resolution = tuple(resolution) if resolution else tuple(self.airframe.camera.sim_resolution)
        self._hfov = self.airframe.camera.hfov_wide_deg
        self.t = 0.0
        self.armed = False
        self.crashed = False
        self._airborne = False
        self._events: list[VehicleEvent] = []
        self._ground_z = 0.0
        self._listeners = Listeners()
        info = p.getDynamicsInfo(self.body, -1, physicsClientId=c)
        self._inertial = (info[3], info[4])
        self._rb = self._rigid_body()
        self._kx = np.zeros(3)
        self._kv = np.zeros(3)
        self._kq = np.array([0.0, 0.0, 0.0, 1.0])
        self._kw = np.zeros(3)
        self.kernel_steps = 0          # physics steps flown by the compiled loop (for tests, bench)
        self.kernel_checked_steps = 0  # ... of which near a building, with PyBullet contact checks
        self._clearance = clearance_map(city, CLEARANCE_MARGIN_M) if integrator == "compiled" else ClearanceMap.empty()
        self._below_m = self.airframe.body.landing_gear_height_m + 0.5   # lowest point under base_link + slack
        # settle on the gear
        for _ in range(int(0.5 / self.dt)):
            p.stepSimulation(physicsClientId=c)
        self.t = 0.0

    # --- the loop ---------------------------------------------------------------------------
    def _rigid_body(self) -> np.ndarray:
        """The ``fastloop`` rigid-body array: PyBullet's mass, inertia and centre of mass of the
        loaded body (so both integrators move the same body), the rotor model's numbers."""
        info = p.getDynamicsInfo(self.body, -1, physicsClientId=self.client)
        if abs(info[4][3]) < 1 - 1e-9:
            raise VehicleError("the compiled loop needs the URDF's inertial frame aligned with base_link")
        r = self.rotors
        rb = np.zeros(fl.R_SIZE)
        rb[fl.R_MASS] = info[0]
        rb[fl.R_INERTIA:fl.R_INERTIA + 3] = info[2]
        rb[fl.R_COM:fl.R_COM + 3] = info[3]
        rb[fl.R_DRAG:fl.R_DRAG + 3] = r.drag
        rb[fl.R_GRAVITY] = GRAVITY
        rb[fl.R_KF], rb[fl.R_KM] = r.kf, r.km
        rb[fl.R_HUBS:fl.R_HUBS + 12] = np.asarray(r.positions, dtype=float).reshape(-1)
        rb[fl.R_SPIN:fl.R_SPIN + 4] = r.spin
        rb[fl.R_TAU_UP], rb[fl.R_TAU_DOWN] = r.tau_up, r.tau_down
        rb[fl.R_W_MIN], rb[fl.R_W_MAX] = r.w_min, r.w_max
        return rb

    def _kernel_ok(self) -> bool:
        if self.integrator != "compiled" or not self.armed or self.crashed or not self._airborne:
            return False
        if self.controller.mode == "idle":
            return False
        z, _ = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        return z[2] - self._ground_z - self.airframe.body.landing_gear_height_m > KERNEL_CLEARANCE_M + 0.5

    def _kernel_steps(self, n: int) -> int:
        """Fly up to n steps with the compiled loop, in batches with a collision check after each;
        returns the steps done (fewer when the vehicle left free flight)."""
        c = self.client
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        lin, ang = p.getBaseVelocity(self.body, physicsClientId=c)
        x, v, q, wb = self._kx, self._kv, self._kq, self._kw
        x[:] = pos
        v[:] = lin
        q[:] = orn
        wb[:] = fl.quat_to_matrix(q).T @ np.asarray(ang)
        if self.rotors.w.dtype != np.float64 or not self.rotors.w.flags.c_contiguous:
            self.rotors.w = np.ascontiguousarray(self.rotors.w, dtype=np.float64)
        ctl = self.controller
        floor = self._ground_z + self.airframe.body.landing_gear_height_m + KERNEL_CLEARANCE_M
        cs, prm, a_inv, out, rb, w_rot = ctl.state_array, ctl.params, ctl.a_inv, ctl.output_array, self._rb, self.rotors.w
        cm = self._clearance
        hmap, hx0, hy0, hres = cm.height, cm.x0, cm.y0, cm.resolution_m
        below = self._below_m
        ww = np.zeros(3)
        calm = np.zeros(3)
        status = np.zeros(1, dtype=np.int64)
        dt, body = self.dt, self.body
        done = 0
        gimbal_dt = 0.0                  # the gimbal (a rate-limited slew) is stepped lazily
        near = fl.near_obstacle(x - fl.mv3(fl.quat_to_matrix(q), rb[fl.R_COM:fl.R_COM + 3]), hmap, hx0, hy0, hres,
                                below)
        while done < n:
            # clear of every building: long batches, no contact query; near one: short batches,
            # each followed by PyBullet's collision detection
            k = min(KERNEL_SYNC_STEPS if near else KERNEL_FREE_STEPS, n - done)
            if self._listeners:          # stop where the next listener is due
                due = self._listeners.next_due()
                k = max(1, min(k, int(math.ceil((due - self.t) / dt - 1e-6))))
            wind = calm if self.wind is None else np.asarray(self.wind.step(k * dt), dtype=float)
            m = fl.fly(k, dt, True, cs, prm, a_inv, out, rb, x, v, q, wb, w_rot, wind, floor, ww,
                       hmap, hx0, hy0, hres, below, not near, status)
            done += m
            self.t += m * dt
            gimbal_dt += m * dt
            p.resetBasePositionAndOrientation(body, x.tolist(), q.tolist(), physicsClientId=c)
            if near:
                p.performCollisionDetection(physicsClientId=c)
                if p.getContactPoints(bodyA=body, physicsClientId=c):
                    p.resetBaseVelocity(body, v.tolist(), ww.tolist(), physicsClientId=c)
                    self._check_contacts(None)
                self.kernel_checked_steps += m
                near = fl.near_obstacle(x - fl.mv3(fl.quat_to_matrix(q), rb[fl.R_COM:fl.R_COM + 3]), hmap, hx0,
                                        hy0, hres, below)
            elif status[0] == fl.FLY_NEAR:
                near = True
            if self._listeners:
                if gimbal_dt:
                    self.gimbal.step(gimbal_dt)
                    gimbal_dt = 0.0
                p.resetBaseVelocity(body, v.tolist(), ww.tolist(), physicsClientId=c)
                self._notify()
            if self.crashed or status[0] in (fl.FLY_FLOOR, fl.FLY_IDLE):
                break
        if gimbal_dt:
            self.gimbal.step(gimbal_dt)
        p.resetBaseVelocity(body, v.tolist(), ww.tolist(), physicsClientId=c)   # PyBullet takes over
        self.kernel_steps += done
        return done

    def _event(self, kind: str, detail: str) -> None:
        st = read_state(self.client, self.body, inertial=self._inertial)
        self._events.append(VehicleEvent(self.t, kind, detail, np.asarray(st.position, dtype=float)))

    def _check_contacts(self, state) -> None:
        c = self.client
        for cp in p.getContactPoints(bodyA=self.body, physicsClientId=c):
            other = cp[2]
            hit = self.scene.identify(other, cp[6], cp[7])  # position and normal on the scene's body
            if hit.kind == "building":
                self._crash(f"hit {hit.describe()} at ({cp[6][0]:.1f}, {cp[6][1]:.1f}, {cp[6][2]:.1f}) m")
                return
            if hit.kind == "ground" and self._airborne:
                if state is None:
                    state = read_state(c, self.body, inertial=self._inertial)
                mode = self.controller.mode
                vz = float(state.velocity[2])
                tilt = self._tilt_deg(state.attitude)
                if mode not in ("land", "idle", "takeoff") or vz < -2.5 or tilt > 45.0:
                    self._crash(f"hit the ground at {abs(vz):.1f} m/s down, tilt {tilt:.0f} deg ({mode} mode)")
                    return

    @staticmethod
    def _tilt_deg(q) -> float:
        x, y, z, w = q
        cz = 1 - 2 * (x * x + y * y)  # body z . world z
        return math.degrees(math.acos(max(-1.0, min(1.0, cz))))

    def _crash(self, detail: str) -> None:
        self.crashed = True
        self.armed = False
        self.controller.idle()
        self._event("crash", detail)

    def step(self, n: int = 1) -> None:
        """Advance the simulation by ``n`` control steps (``self.dt`` s each)."""
        c = self.client
        left = int(n)
        while left > 0:
            if self._kernel_ok():
                k = self._kernel_steps(left)
                left -= k
                if self.crashed:
                    return
                if k:
                    continue
            left -= 1
            state = read_state(c, self.body, self.scene.ground_body, self._inertial)
            if self.armed and not self.crashed:
                cmd = self.controller.update(state, self.dt)
            else:
                cmd = np.zeros(self.airframe.rotor.count)
            wind = self.wind.step(self.dt) if self.wind is not None else None
            self.rotors.apply(c, self.body, self.dt, cmd, wind)
            self.gimbal.step(self.dt)
            for name, ang in (("gimbal_yaw_joint", self.gimbal.yaw), ("gimbal_pitch_joint", self.gimbal.pitch)):
                j = self._joints.get(name)
                if j is not None:
                    p.resetJointState(self.body, j, ang, physicsClientId=c)
            p.stepSimulation(physicsClientId=c)
            self.t += self.dt
            height = float(state.position[2]) - self._ground_z - self.airframe.body.landing_gear_height_m
            if not self._airborne and height > 0.5:
                self._airborne = True
                self._event("takeoff", f"airborne at t = {self.t:.2f} s")
            if self.controller.mode == "idle" and self._airborne and self.controller.landed:
                self._airborne = False
                self._event("landed", f"landed at ({state.position[0]:.1f}, {state.position[1]:.1f}) m")
            self._check_contacts(state)
            if self._listeners:
                self._notify()
            if self.crashed:
                return

    def _notify(self) -> None:
        self._listeners.notify(self.t, self.state)

    def _run_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        end = self.t + float(timeout_s)
        while self.t < end:
            self.step(max(1, int(round(0.05 / self.dt))))  # 50 ms between checks
            if self.crashed:
                return False
            if done():
                return True
        return False

    def _require_flying(self, what: str) -> None:
        if self.crashed:
            raise VehicleError(f"cannot {what}: the vehicle crashed ({self._last('crash')})")
        if not self.armed:
            raise VehicleError(f"cannot {what}: not armed")

    def _last(self, kind: str) -> str:
        for e in reversed(self._events):
            if e.kind == kind:
                return e.detail
        return ""

    # --- Vehicle protocol -----------------------------------------------------------------
    def arm(self) -> None:
        if self.crashed:
            raise VehicleError(f"cannot arm: the vehicle crashed ({self._last('crash')})")
        self.armed = True

    def takeoff(self, altitude_m: float, timeout_s: float = 30.0) -> bool:
        """Climb to ``altitude_m`` above the ground (of the base link) and hover there."""
        z = self.start_takeoff(altitude_m)
        return self._run_until(lambda: self._near(z_only=z, tol=0.3), timeout_s)

    def _near(self, target=None, z_only: float | None = None, tol: float = 0.3) -> bool:
        st = read_state(self.client, self.body, inertial=self._inertial)
        v = float(np.linalg.norm(st.velocity))
        if z_only is not None:
            return abs(float(st.position[2]) - z_only) < tol and v < 0.5
        return float(np.linalg.norm(np.asarray(st.position) - target)) < tol

    def goto(self, position: Sequence[float], speed_m_s: float | None = None, yaw: float | None = None,
             tolerance_m: float = 0.3, timeout_s: float = 120.0) -> bool:
        """Fly a straight line to the ENU ``position`` at ``speed_m_s`` (default cruise)."""
        target = self.start_goto(position, speed_m_s, yaw)
        return self._run_until(lambda: self._near(target, tol=tolerance_m), timeout_s)

    # Non-blocking commands (the MAVLink SITL endpoint drives the simulation with these and
    # :meth:`step`; the blocking Vehicle methods above are these plus a wait).
    def start_takeoff(self, altitude_m: float) -> float:
        """Begin a climb to ``altitude_m`` above the ground; returns the target ENU z (m)."""
        self._require_flying("take off")
        if not (math.isfinite(altitude_m) and altitude_m > 0):
            raise VehicleError(f"take-off altitude must be > 0 m, got {altitude_m}")
        z = self._ground_z + float(altitude_m)
        self.controller.takeoff(z)
        return z

    def start_goto(self, position: Sequence[float], speed_m_s: float | None = None,
                   yaw: float | None = None) -> np.ndarray:
        """Begin a straight leg to the ENU ``position``; returns the target (3,)."""
        self._require_flying("fly")
        target = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(target)):
            raise VehicleError(f"goto target must be finite, got {list(target)}")
        self.controller.set_position_target(target, speed_m_s or self.cruise_speed, yaw)
        return target

    def start_land(self) -> None:
        """Begin a landing where the vehicle is (motors cut on touchdown)."""
        self._require_flying("land")
        self.controller.land()

    def hold(self) -> None:
        """Hold the current position (a position target where the vehicle is now)."""
        self._require_flying("hold")
        st = self.state()
        self.controller.set_position_target(st.position, self.cruise_speed, None)

    def disarm(self) -> None:
        """Motors off now (only sensible on the ground)."""
        self.armed = False
        self.controller.idle()

    @property
    def mode(self) -> str:
        """The flight controller's mode: idle, takeoff, position, velocity, land."""
        return self.controller.mode

    def goto_cell(self, cell: Sequence[int], speed_m_s: float | None = None, timeout_s: float = 120.0,
                  tolerance_m: float = 0.3) -> bool:
        """Fly to the centre of a grid cell of the world (:func:`scmp_sim.vehicle.fly_to_cell`)."""
        return fly_to_cell(self, cell, speed_m_s, timeout_s, tolerance_m)

    def set_velocity(self, velocity: Sequence[float], yaw_rate: float = 0.0, duration_s: float = 0.0) -> None:
        self._require_flying("set a velocity")
        self.controller.set_velocity_target(np.asarray(velocity, dtype=float), yaw_rate)
        if duration_s > 0:
            self.step(int(round(duration_s / self.dt)))

    def set_gimbal(self, pitch_deg: float, yaw_deg: float = 0.0, wait: bool = True) -> bool:
        """Command the gimbal (Z3 limits saturate: returns False then); ``wait`` steps until reached."""
        if not (math.isfinite(pitch_deg) and math.isfinite(yaw_deg)):
            raise VehicleError(f"gimbal angles must be finite, got {pitch_deg}, {yaw_deg}")
        ok = self.gimbal.command(pitch_deg, yaw_deg)
        if not ok:
            self._event("limit", f"gimbal command ({pitch_deg:g}, {yaw_deg:g}) deg saturated to "
                                 f"({self.gimbal.target_deg[0]:g}, {self.gimbal.target_deg[1]:g})")
        if wait:
            n = int(math.ceil(self.gimbal.time_to_reach() / self.dt)) + 1
            self.step(n)
        return ok

    def set_camera_mode(self, mode: str) -> None:
        """A planner camera mode (assets/m100/params.toml [camera_modes]) as gimbal set-points."""
        m = camera_mode(mode, error=VehicleError)
        self._hfov = m.hfov_deg
        # the mode's yaw is world-fixed (ENU): the gimbal pans against the airframe's heading
        self.set_gimbal(m.pitch_deg, body_relative_yaw_deg(m.yaw_deg, self.state().yaw), wait=False)

    def state(self) -> VehicleState:
        st = read_state(self.client, self.body, inertial=self._inertial)
        return VehicleState(self.t, np.asarray(st.position, dtype=float), np.asarray(st.velocity, dtype=float),
                            np.asarray(st.attitude, dtype=float), np.asarray(st.angular_velocity, dtype=float),
                            self.rotors.w.copy(), self.gimbal.pitch, self.gimbal.yaw, self.armed, self._airborne,
                            self.crashed)

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        st = read_state(self.client, self.body, inertial=self._inertial)
        return self.gimbal.camera_pose(st.position, st.attitude)

    def capture(self) -> CameraFrame:
        st = read_state(self.client, self.body, inertial=self._inertial)
        pos, rot = self.gimbal.camera_pose(st.position, st.attitude)
        k = camera_intrinsics(self.airframe, self.resolution, hfov_deg=self._hfov)
        return self.renderer.capture(self.scene, pos, rot, k, self.t, uav_pose=(st.position, st.attitude))

    def land(self, timeout_s: float | None = None) -> bool:
        """Descend at the controller's landing speed and cut the motors on touchdown; the default
        timeout is the time that descent takes from here plus 30 s."""
        if timeout_s is None:
            h = float(self.state().position[2]) - self._ground_z
            timeout_s = max(h, 0.0) / self.controller.gains.land_speed_m_s + 30.0
        self.start_land()
        ok = self._run_until(lambda: self.controller.landed, timeout_s)
        if ok:
            self.armed = False
            self._run_until(lambda: float(self.rotors.w.max()) == 0.0, 2.0)  # rotors spin down
        return ok

    def events(self) -> list[VehicleEvent]:
        return list(self._events)

    def add_listener(self, callback: Callable[[VehicleState], None], hz: float) -> None:
        """Call ``callback(state)`` every 1/hz simulated seconds while commands run (telemetry)."""
        self._listeners.add(callback, hz, self.t)

    def remove_listener(self, callback: Callable[[VehicleState], None]) -> None:
        self._listeners.remove(callback)

    def close(self) -> None:
        try:
            if self.renderer.split is not None:
                self.renderer.split.close()
            self.scene.close()
        finally:
            if p.isConnected(self.client):
                p.disconnect(self.client)

    def __enter__(self) -> "SimVehicle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def sim_vehicle_for(scenario, *, mesh_set=None, cache_dir=None, **kw) -> SimVehicle:
    """A SimVehicle standing at the scenario's start column, over its city: the built meshes
    ``mesh_set`` (scmp_sim.world.mesh.build_meshes), else those of the mesh cache ``cache_dir``."""
    if scenario.city is None:
        raise VehicleError(f"world {scenario.name} has no city to fly in (a pure grid world)")
    ms = mesh_set if mesh_set is not None else build_meshes(scenario.city, cache_dir)
    return SimVehicle(scenario.city, ms, scenario.grid, start_cell=scenario.mission.world.start,
                      cruise_speed=scenario.cruise_speed, **kw)

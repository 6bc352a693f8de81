"""A pure-JAX twin of PyFlyt 0.29.0's `QuadX-Waypoints-v4` (flattened with
`FlattenWaypointEnv(context_length=2)`), registered as `quadx_waypoints`: this module owns the
Crazyflie 2.x (`cf2x`) QuadX model, its flight-mode-0 controller, the rigid-body integrator that
stands in for PyBullet, and the Waypoints task (targets, dense reward, termination, truncation), as one
`Env` whose `reset` / `step` are pure, jittable and vmappable.

What is reproduced, and from where (PyFlyt 0.29.0 / pybullet 3.2.7 sources):

* timing -- 240 Hz physics, 120 Hz control (the rate PID runs on the first physics step of each
  control step, `QuadX.update_control`), 30 Hz agent (4 control steps per `step`,
  `QuadXBaseEnv.step`), with the reset's 10 settling control steps (`end_reset`);
* controller -- flight mode 0: body-rate PID (`PID.step`, gains of `cf2x.yaml`) + collective thrust
  clipped to [0, 1], the motor mix and its saturation handling, PWM clipped to [0.05, 1];
* motors -- first-order lag (tau = 0.01 s), thrust = kT (throttle max_rpm)^2 at each arm, yaw torque
  kQ (throttle max_rpm)^2 with the cf2x signs, and PyFlyt's motor noise *as implemented*:
  `np_random.normal(*throttle.shape)` is `normal(loc=4)`, one N(4, 1) draw shared by the 4 motors, so
  `throttle *= 1 + 0.02 N(4, 1)` every physics step (a +8 % mean boost, ~1.22 x PWM at steady
  state, not zero-mean noise);
* aerodynamics -- body drag -sign(v) 0.5 rho Cd A v^2 per body axis (`BoringBodies`) and rotational
  drag -sign(w) 1e-4 w^2 on the body rates, skipped after a contact (as `QuadX.update_physics`);
  PyBullet's own linear/angular damping is disabled by PyFlyt (`disable_artificial_damping`);
* integrator -- PyBullet's btMultiBody step for a free base (btMultiBody.cpp,
  `computeAccelerationsArticulatedBodyAlgorithmMultiDof`, `stepPositionsMultiDof`): Newton-Euler
  with the gyroscopic term, semi-implicit Euler (velocities first, then positions with the new
  velocities), the orientation advanced by the exponential map of the new world angular velocity;
* observations -- `[ang_vel_body(3), quat(4), lin_vel_body(3), lin_pos(3), prev_action(4),
  throttle(4), target_delta_1(3), target_delta_2(3)]` (27), the quaternion re-made from PyBullet's
  Euler angles exactly as `compute_attitude` does (`getQuaternionFromEuler(getEulerFromQuaternion(q))`),
  target deltas in the body frame, zero rows once fewer than 2 targets remain; the observation of the
  step that reaches a target still shows that target (PyFlyt computes the state before advancing);
* task -- 4 targets sampled as `WaypointHandler.reset`, reach distance 0.2, dome radius 5, reward
  -0.1 per step plus, per control step, max(3 progress, 0) + 0.1 / distance - 0.01 yaw_rate^2,
  replaced by -100 on a crash / leaving the dome and by +100 on reaching a target; a step stops
  early at the control step that ends the episode (as PyFlyt's `break`);
* ends -- *terminated*: ground contact or leaving the dome; *truncated*: all targets reached (PyFlyt
  sets `truncation` there, not termination) or the step counter exceeding 300 (PyFlyt's check runs
  before its counter increments, so the 302nd step truncates after one control step).

Known differences from PyBullet (see docs/quadx.md for the measured size of each):

* float32 arithmetic (PyBullet computes in float64), so chaotic closed-loop flight drifts slowly;
* ground contact is a geometric test, not Bullet's collision pipeline: the contact flag is raised
  when a corner of the 0.09 x 0.09 x 0.02 m collision box is at or below z = 0 at the start of a
  physics step (Bullet detects contacts on the pre-step pose too); the twin applies no contact
  forces, so the state *after* a ground contact (only seen as the final observation of a
  terminated episode, never bootstrapped from) and the bonus terms of that crash step differ;
* motor noise uses JAX's random stream, not numpy's: the same distribution, not the same draws;
  targets likewise.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from oc_jax.envs.base import Env, EnvState, RenderSpec, initial_state

# --- cf2x parameters (PyFlyt/models/vehicles/cf2x/cf2x.yaml and cf2x.urdf) -------------------------
MASS = 0.027
INERTIA = (1.4e-5, 1.4e-5, 2.17e-5)  # diagonal, body frame (URDF_USE_INERTIA_FROM_FILE)
GRAVITY = 9.81
TOTAL_THRUST = 2.0
THRUST_COEF = 3.16e-10
TORQUE_COEF = 7.94e-12
MOTOR_TAU = 0.01
NOISE_RATIO = 0.02
MAX_RPM = math.sqrt(TOTAL_THRUST / (4 * THRUST_COEF))
# arm positions: the inertial origins of prop1..prop4_link (links 0..3), where Bullet applies the
# link forces (a link's frame is its centre of mass)
MOTOR_XY = ((0.028, -0.028), (-0.028, 0.028), (0.028, 0.028), (-0.028, -0.028))
MOTOR_TORQUE_SIGN = (-1.0, -1.0, 1.0, 1.0)
MOTOR_MAP = ((-1.0, -1.0, -1.0, 1.0),  # QuadX.motor_map: pwm = map @ [p, q, r, T]
             (1.0, 1.0, -1.0, 1.0),
             (1.0, -1.0, 1.0, 1.0),
             (-1.0, 1.0, 1.0, 1.0))
DRAG_CONST = 0.5 * 1.225 * 3.0 * 4.0e-4  # BoringBodies: 0.5 rho drag_coef_xyz drag_area_xyz
DRAG_COEF_PQR = 1.0e-4
KP = (4.0e-2, 4.0e-2, 8.0e-2)  # control_params.ang_vel
KI = (5.0e-7, 5.0e-7, 2.7e-4)
KD = (1.0e-4, 1.0e-4, 0.0)
PID_LIM = 1.0
BOX_HALF = (0.045, 0.045, 0.01)  # collision box 0.09 x 0.09 x 0.02 m
# contact when the lowest box corner is at or below this height on the pre-step pose: pybullet 3.2.7
# reports a plane contact for corner heights <= 0 and none from +0.0005 m up, upright or tilted
# (experiments/validate/quadx_validate.py --contact)
CONTACT_Z = 0.0

# --- timing and task (QuadXBaseEnv / QuadXWaypointsEnv / WaypointHandler defaults) ----------------
PHYSICS_HZ, CONTROL_HZ, AGENT_HZ = 240, 120, 30
DT = 1.0 / PHYSICS_HZ
DT_CTRL = 1.0 / CONTROL_HZ
PHYSICS_PER_CONTROL = PHYSICS_HZ // CONTROL_HZ  # 2
CONTROL_PER_STEP = 120 // AGENT_HZ  # 4 (env_step_ratio)
SETTLE_CONTROL_STEPS = 10  # end_reset: `for _ in range(10): env.step()`
MAX_STEPS = int(AGENT_HZ * 10.0)  # max_duration_seconds = 10
NUM_TARGETS = 4
CONTEXT = 2
REACH_DISTANCE = 0.2
DOME = 5.0
MIN_HEIGHT = 0.1
START_Z = 1.0
ACTION_LOW = (-math.pi, -math.pi, -math.pi, 0.0)
ACTION_HIGH = (math.pi, math.pi, math.pi, 0.8)
OBS_SIZE = 21 + 3 * CONTEXT
# What evaluation shows of a QuadX-Waypoints episode (the twin, and PyFlyt's env through the host
# pool's probe): the drone's 3-D path with the episode's waypoints
RENDER_SPEC = RenderSpec("trajectory", quantities=(("x", "position", 0), ("y", "position", 1),
                                                  ("z", "position", 2)),
                         panels=("z",), per_episode=("targets",))


@struct.dataclass
class Drone:
    """Physical and controller state of one QuadX (world frame unless said otherwise).

    pos [3], quat [4] (x, y, z, w: body -> world, PyBullet's order), quat_link [4] the orientation
    Bullet's links last cached (the pose at the start of the previous physics step: a link's
    `m_cachedWorldTransform` is refreshed by `forwardKinematics` inside `stepSimulation`, before the
    integration, so the LINK_FRAME forces PyFlyt applies between two steps are rotated by the pose of
    one step earlier), vel [3], omega [3],
    throttle [4] (motor states), pwm [4] (held between control steps), integral [3] and
    prev_error [3] (rate PID), contact [] bool (a ground contact was detected on the last physics
    step: suppresses the rotational drag on the next one, as PyFlyt's `getContactPoints` check).
    """

    pos: jax.Array
    quat: jax.Array
    quat_link: jax.Array
    vel: jax.Array
    omega: jax.Array
    throttle: jax.Array
    pwm: jax.Array
    integral: jax.Array
    prev_error: jax.Array
    contact: jax.Array


@struct.dataclass
class QuadXState:
    """The twin's `EnvState.inner`: the drone, the task, and the motor-noise key.

    targets [4, 3] world positions (`reached` of them already reached, the rest in order),
    reached [] int32, distance [] float (distance to the next target at the last control step;
    inf before the first, as WaypointHandler's `new_distance`), action [4] the last scaled action,
    step_count [] int32 (PyFlyt's `step_count`), collision / out_of_bounds [] bool (the episode's
    end causes, as PyFlyt's info), rng [2] the motor-noise key.
    """

    drone: Drone
    targets: jax.Array
    reached: jax.Array
    distance: jax.Array
    action: jax.Array
    step_count: jax.Array
    collision: jax.Array
    out_of_bounds: jax.Array
    rng: jax.Array


# --- PyBullet's rotation helpers (pybullet.c, btQuaternion / btMatrix3x3) --------------------------
def quat_to_matrix(q: jax.Array) -> jax.Array:
    """[4] (x, y, z, w) -> [3, 3] body -> world rotation (getMatrixFromQuaternion, row-major)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    s = 2.0 / jnp.sum(q * q)
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    return jnp.stack([jnp.stack([1.0 - (yy + zz), xy - wz, xz + wy]),
                      jnp.stack([xy + wz, 1.0 - (xx + zz), yz - wx]),
                      jnp.stack([xz - wy, yz + wx, 1.0 - (xx + yy)])])


def euler_from_quat(q: jax.Array) -> jax.Array:
    """[4] -> [3] roll, pitch, yaw as pybullet's getEulerFromQuaternion (with its gimbal branches)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    sarg = -2.0 * (x * z - w * y)
    roll = jnp.arctan2(2.0 * (y * z + w * x), w * w - x * x - y * y + z * z)
    pitch = jnp.arcsin(jnp.clip(sarg, -1.0, 1.0))
    yaw = jnp.arctan2(2.0 * (x * y + w * z), w * w + x * x - y * y - z * z)
    lo, hi = sarg <= -0.99999, sarg >= 0.99999
    roll = jnp.where(lo | hi, 0.0, roll)
    pitch = jnp.where(lo, -0.5 * math.pi, jnp.where(hi, 0.5 * math.pi, pitch))
    yaw = jnp.where(lo, 2.0 * jnp.arctan2(x, -y), jnp.where(hi, 2.0 * jnp.arctan2(-x, y), yaw))
    return jnp.stack([roll, pitch, yaw])


def quat_from_euler(rpy: jax.Array) -> jax.Array:
    """[3] roll, pitch, yaw -> [4] (x, y, z, w) as getQuaternionFromEuler (btQuaternion::setEulerZYX)."""
    cr, sr = jnp.cos(0.5 * rpy[0]), jnp.sin(0.5 * rpy[0])
    cp, sp = jnp.cos(0.5 * rpy[1]), jnp.sin(0.5 * rpy[1])
    cy, sy = jnp.cos(0.5 * rpy[2]), jnp.sin(0.5 * rpy[2])
    return jnp.stack([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                      cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def _quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return jnp.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by + ay * bw + az * bx - ax * bz,
                      aw * bz + az * bw + ax * by - ay * bx, aw * bw - ax * bx - ay * by - az * bz])


def integrate_quat(q: jax.Array, omega: jax.Array, dt: float) -> jax.Array:
    """btMultiBody::stepPositionsMultiDof for the base: q <- exp(omega dt) q (omega in the world
    frame), sinc by its Taylor series below |omega| = 0.001, the angle limited to pi/4 per step."""
    angle = jnp.sqrt(jnp.sum(omega * omega))
    angle = jnp.where(angle * dt > 0.25 * math.pi, 0.25 * math.pi / dt, angle)
    safe = jnp.where(angle < 1e-3, 1.0, angle)
    scale = jnp.where(angle < 1e-3, 0.5 * dt - dt ** 3 * 0.020833333333 * angle * angle,
                      jnp.sin(0.5 * angle * dt) / safe)
    dq = jnp.concatenate([omega * scale, jnp.cos(0.5 * angle * dt)[None]])
    out = _quat_mul(dq, q)
    return out / jnp.sqrt(jnp.sum(out * out))


# --- controller and physics --------------------------------------------------------------------------
def _const(x, dtype) -> jax.Array:
    return jnp.asarray(x, dtype)


def control(drone: Drone, setpoint: jax.Array) -> Drone:
    """One 120 Hz control update (QuadX.update_control, mode 0): rate PID on the body angular
    velocity, thrust clipped to [0, 1], motor mix, saturation handling, PWM in [0.05, 1]."""
    dt = drone.pos.dtype
    rot = quat_to_matrix(drone.quat)
    rates = rot.T @ drone.omega  # state[0]: body-frame angular velocity
    error = setpoint[:3] - rates
    kp, ki, kd = _const(KP, dt), _const(KI, dt), _const(KD, dt)
    integral = jnp.clip(drone.integral + ki * error * DT_CTRL, -PID_LIM, PID_LIM)  # PID.step
    derivative = kd * (error - drone.prev_error) / DT_CTRL
    out = jnp.clip(kp * error + integral + derivative, -PID_LIM, PID_LIM)
    cmd = jnp.concatenate([out, jnp.clip(setpoint[3:], 0.0, 1.0)])
    pwm = _const(MOTOR_MAP, dt) @ cmd
    high, low = jnp.max(pwm), jnp.min(pwm)
    pwm_max, pwm_min = jnp.minimum(high, 1.0), jnp.maximum(low, 0.05)

    def ratio(num, den):  # PyFlyt divides unguarded; a zero denominator only occurs at exact ties
        return jnp.where(den == 0, 0.0, num / jnp.where(den == 0, 1.0, den))

    add = ratio(pwm_min - low, pwm_max - low) * (pwm_max - pwm)
    sub = ratio(high - pwm_max, high - pwm_min) * (pwm - pwm_min)
    pwm = jnp.where(high != low, pwm + add - sub, pwm)
    return drone.replace(pwm=jnp.clip(pwm, 0.05, 1.0), integral=integral, prev_error=error)


def box_min_z(drone: Drone) -> jax.Array:
    """Height of the lowest corner of the collision box."""
    rot = quat_to_matrix(drone.quat)
    half = _const(BOX_HALF, drone.pos.dtype)
    return drone.pos[2] - jnp.sum(jnp.abs(rot[2]) * half)


def physics(drone: Drone, noise: jax.Array) -> Drone:
    """One 240 Hz physics step: QuadX.update_physics (body drag, motors, rotational drag) then
    PyBullet's stepSimulation for a free rigid body. `noise` [] is the motor-noise factor
    0.02 N(4, 1) (0 with noise off)."""
    dt = drone.pos.dtype
    contact = box_min_z(drone) <= CONTACT_Z  # Bullet's collision pass sees the pre-step pose
    rot = quat_to_matrix(drone.quat)
    # LINK_FRAME forces/torques on links 0..4 are rotated by the links' cached (one step old) basis;
    # in the current body frame that is the small rotation `stale` (identity when not rotating)
    stale = rot.T @ quat_to_matrix(drone.quat_link)
    v_b, w_b = rot.T @ drone.vel, rot.T @ drone.omega
    # motors (Motors.physics_update): lag, then noise proportional to the throttle
    throttle = drone.throttle + (DT / MOTOR_TAU) * (drone.pwm - drone.throttle)
    throttle = throttle + noise * throttle
    rpm = throttle * MAX_RPM
    rpm2 = rpm * rpm * jnp.sign(rpm)
    thrust = THRUST_COEF * rpm2  # [4] along the links' z
    xy = _const(MOTOR_XY, dt)
    arm = jnp.stack([jnp.sum(xy[:, 0] * thrust), jnp.sum(xy[:, 1] * thrust), 0.0 * thrust[0]])
    axis = stale[:, 2]
    force_b = jnp.sum(thrust) * axis
    # sum_i r_i x (f_i axis) with r_i = (x_i, y_i, 0) the arm positions; yaw torque kQ rpm^2 about axis
    tau_b = jnp.cross(arm, axis) + jnp.sum(_const(MOTOR_TORQUE_SIGN, dt) * TORQUE_COEF * rpm2) * axis
    drag = -jnp.sign(v_b) * DRAG_CONST * v_b * v_b  # BoringBodies.physics_update (link 4)
    force_b = force_b + stale @ drag
    drag_pqr = -jnp.sign(w_b) * DRAG_COEF_PQR * w_b * w_b  # on the base: its current basis
    tau_b = tau_b + jnp.where(drone.contact, 0.0, drag_pqr)  # skipped while in contact
    # btMultiBody: alpha_b = I^-1 (tau - w x I w); world accelerations; semi-implicit Euler
    inertia = _const(INERTIA, dt)
    alpha_b = (tau_b - jnp.cross(w_b, inertia * w_b)) / inertia
    acc = rot @ force_b / MASS + _const((0.0, 0.0, -GRAVITY), dt)
    vel = drone.vel + DT * acc
    omega = drone.omega + DT * (rot @ alpha_b)
    pos = drone.pos + DT * vel
    quat = integrate_quat(drone.quat, omega, DT)
    return drone.replace(pos=pos, quat=quat, quat_link=drone.quat, vel=vel, omega=omega,
                         throttle=throttle, contact=contact)


def control_step(drone: Drone, setpoint: jax.Array, noise: jax.Array) -> tuple[Drone, jax.Array]:
    """One Aviary.step (120 Hz): control on the first of 2 physics steps. noise [2] per physics step.
    -> (drone, any ground contact in this control step [] bool)."""
    drone = control(drone, setpoint)
    hit = jnp.zeros((), bool)
    for i in range(PHYSICS_PER_CONTROL):
        drone = physics(drone, noise[i])
        hit = hit | drone.contact
    return drone, hit


# --- task ----------------------------------------------------------------------------------------------
def sample_targets(rng: jax.Array, dtype=jnp.float32) -> jax.Array:
    """WaypointHandler.reset: [4, 3] targets, polar angles uniform in [0, 2 pi), distance in
    [1, 0.9 dome), z = |d cos phi| floored at min_height (one uniform draw for all 12 numbers)."""
    u = jax.random.uniform(rng, (3, NUM_TARGETS), dtype)
    theta, phi = 2.0 * math.pi * u[0], 2.0 * math.pi * u[1]
    dist = 1.0 + (DOME * 0.9 - 1.0) * u[2]
    x = dist * jnp.sin(phi) * jnp.cos(theta)
    y = dist * jnp.sin(phi) * jnp.sin(theta)
    z = jnp.abs(dist * jnp.cos(phi))
    return jnp.stack([x, y, jnp.where(z > MIN_HEIGHT, z, MIN_HEIGHT)], axis=-1)


def attitude(drone: Drone) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """-> (body angular velocity [3], observation quaternion [4], body linear velocity [3],
    body -> world rotation of that quaternion [3, 3]) as QuadX.update_state / compute_attitude."""
    rot = quat_to_matrix(drone.quat)
    q_obs = quat_from_euler(euler_from_quat(drone.quat))
    return rot.T @ drone.omega, q_obs, rot.T @ drone.vel, quat_to_matrix(q_obs)


def target_deltas(s: QuadXState, rot_obs: jax.Array) -> jax.Array:
    """[4, 3] body-frame deltas to the targets still to reach, first the next one (rows past the
    remaining count are garbage; `observe` masks them)."""
    order = jnp.clip(jnp.arange(NUM_TARGETS) + s.reached, 0, NUM_TARGETS - 1)
    return (s.targets[order] - s.drone.pos) @ rot_obs


def observe(s: QuadXState) -> jax.Array:
    """[27] FlattenWaypointEnv(context_length=2) of QuadXWaypointsEnv.compute_state."""
    w_b, q_obs, v_b, rot_obs = attitude(s.drone)
    deltas = target_deltas(s, rot_obs)[:CONTEXT]
    valid = (jnp.arange(CONTEXT) < NUM_TARGETS - s.reached)[:, None]
    return jnp.concatenate([w_b, q_obs, v_b, s.drone.pos, s.action, s.drone.throttle,
                            jnp.where(valid, deltas, 0.0).reshape(-1)])


class QuadXWaypoints(Env):
    """The twin as an `Env`: actions in [-1, 1]^4, rescaled like the host adapter to
    [-pi, pi]^3 x [0, 0.8] (roll/pitch/yaw rate setpoints in rad/s, collective thrust).

    noise: PyFlyt's motor noise (True, as the registered env); False is `noise_ratio = 0`, used by
    the step-by-step validation. dtype: float32 (default) or float64 (needs jax x64).
    """

    def __init__(self, noise: bool = True, dtype=jnp.float32):
        self.noise = noise
        self.dtype = dtype

    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    @property
    def action_size(self) -> int:
        return 4

    def scale_action(self, action: jax.Array) -> jax.Array:
        """[-1, 1] (clipped) -> the Box [low, high], as HostVecEnv.scale_action."""
        low, high = _const(ACTION_LOW, self.dtype), _const(ACTION_HIGH, self.dtype)
        c = jnp.clip(action.astype(self.dtype), -1.0, 1.0)
        return low + (c + 1.0) * 0.5 * (high - low)

    def _noise(self, rng: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
        """-> (next key, [n, 2] noise factors 0.02 N(4, 1), one draw per physics step)."""
        if not self.noise:
            return rng, jnp.zeros((n, PHYSICS_PER_CONTROL), self.dtype)
        rng, key = jax.random.split(rng)
        draws = 4.0 + jax.random.normal(key, (n, PHYSICS_PER_CONTROL), self.dtype)
        return rng, NOISE_RATIO * draws

    def initial_drone(self) -> Drone:
        z3, z4 = jnp.zeros(3, self.dtype), jnp.zeros(4, self.dtype)
        level = jnp.asarray([0.0, 0.0, 0.0, 1.0], self.dtype)
        return Drone(pos=jnp.asarray([0.0, 0.0, START_Z], self.dtype), quat=level, quat_link=level,
                     vel=z3, omega=z3,
                     throttle=z4, pwm=z4, integral=z3, prev_error=z3, contact=jnp.zeros((), bool))

    def settle(self, noise: jax.Array) -> Drone:
        """The reset's 10 settling control steps (end_reset), noise [10, 2], computed on the vertical
        axis only. From rest, level, with setpoint (0, 0, 0, -1) (mode 0's preset, thrust clipped
        to 0) every quantity `control_step` would compute off that axis is exactly zero: the rate
        error is 0, so the PID output and state stay 0, the mix gives 4 equal PWMs (0 -> clipped to
        0.05) and the 4 equal thrusts cancel in roll, pitch and yaw; the motor noise is one draw
        shared by the motors. So throttle, height and vertical speed follow the same formulas as
        `physics` with omega = 0 and quat = identity (float32 differences of ~1 ulp), for ~1/10 of
        the cost of the full steps in a per-step auto-reset."""
        t0, z0, v0 = (jnp.zeros((), self.dtype), jnp.asarray(START_Z, self.dtype),
                      jnp.zeros((), self.dtype))

        def one(carry, nz):
            t, z, v = carry
            t = t + (DT / MOTOR_TAU) * (0.05 - t)
            t = t + nz * t
            rpm = t * MAX_RPM
            f = 4.0 * THRUST_COEF * rpm * rpm - jnp.sign(v) * DRAG_CONST * v * v
            v = v + DT * (f / MASS - GRAVITY)
            return (t, z + DT * v, v), None

        (t, z, v), _ = jax.lax.scan(one, (t0, z0, v0), noise.reshape(-1), unroll=True)
        d = self.initial_drone()
        return d.replace(pos=d.pos.at[2].set(z), vel=d.vel.at[2].set(v), throttle=jnp.full(4, t),
                         pwm=jnp.full(4, 0.05, self.dtype))

    def reset_from(self, targets: jax.Array, rng: jax.Array) -> EnvState:
        """Reset with given targets [4, 3]: spawn at (0, 0, 1) level and at rest, then the 10
        settling control steps (`settle`)."""
        rng, noise = self._noise(rng, SETTLE_CONTROL_STEPS)
        drone = self.settle(noise)
        false = jnp.zeros((), bool)
        s = QuadXState(drone=drone, targets=targets.astype(self.dtype), reached=jnp.zeros((), jnp.int32),
                       distance=jnp.asarray(jnp.inf, self.dtype), action=jnp.zeros(4, self.dtype),
                       step_count=jnp.zeros((), jnp.int32), collision=false, out_of_bounds=false, rng=rng)
        s = s.replace(distance=self._distance(s))  # compute_state at the end of end_reset
        return initial_state(s, observe(s).astype(jnp.float32))

    def physics(self, state: EnvState) -> dict[str, jax.Array]:
        """The drone's position [3] and the episode's waypoints [4, 3], as the host pool's probe of
        PyFlyt's env records them."""
        return {"position": state.inner.drone.pos.astype(jnp.float32),
                "targets": state.inner.targets.astype(jnp.float32)}

    @property
    def render_spec(self) -> RenderSpec:
        return RENDER_SPEC

    def reset(self, rng: jax.Array) -> EnvState:
        k_targets, k_noise = jax.random.split(rng)
        return self.reset_from(sample_targets(k_targets, self.dtype), k_noise)


    @staticmethod
    def _distance(s: QuadXState) -> jax.Array:
        _, _, _, rot_obs = attitude(s.drone)
        return jnp.sqrt(jnp.sum(target_deltas(s, rot_obs)[0] ** 2))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        s0: QuadXState = state.inner
        setpoint = self.scale_action(action)
        rng, noise = self._noise(s0.rng, CONTROL_PER_STEP)
        over_time = s0.step_count > MAX_STEPS  # compute_base_term_trunc_reward, before the increment
        s0 = s0.replace(action=setpoint, rng=rng)
        reward0 = jnp.asarray(-0.1, self.dtype)
        false = jnp.zeros((), bool)

        def sub(carry, nz):
            s, reward, term, trunc, obs = carry
            ended = term | trunc  # PyFlyt breaks out of the loop once the episode has ended
            drone, hit = control_step(s.drone, setpoint, nz)
            s1 = s.replace(drone=drone)
            obs1 = observe(s1)  # compute_state (before advancing targets)
            new_distance = self._distance(s1)
            progress = jnp.where(jnp.isinf(s.distance), 0.0, s.distance - new_distance)
            oob = jnp.sqrt(jnp.sum(drone.pos ** 2)) > DOME
            r = jnp.where(hit | oob, -100.0, reward)
            w_b, _, _, _ = attitude(drone)
            r = r + jnp.maximum(3.0 * progress, 0.0) + 0.1 / new_distance - 0.01 * w_b[2] ** 2
            reached = new_distance < REACH_DISTANCE
            r = jnp.where(reached, 100.0, r)
            n_reached = s.reached + reached.astype(jnp.int32)
            s1 = s1.replace(distance=new_distance, reached=n_reached,
                            collision=s.collision | hit, out_of_bounds=s.out_of_bounds | oob)
            term1 = term | hit | oob
            trunc1 = trunc | over_time | (n_reached >= NUM_TARGETS)
            keep = lambda a, b: jax.tree.map(lambda x, y: jnp.where(ended, x, y), a, b)  # noqa: E731
            return keep((s, reward, term, trunc, obs), (s1, r, term1, trunc1, obs1)), None

        init = (s0, reward0, false, false, state.obs.astype(self.dtype))
        (s, reward, term, trunc, obs), _ = jax.lax.scan(sub, init, noise)
        s = s.replace(step_count=s0.step_count + 1)
        obs = obs.astype(jnp.float32)
        return state.replace(inner=s, obs=obs, final_obs=obs, reward=reward.astype(jnp.float32),
                             terminated=term, truncated=trunc & ~term)

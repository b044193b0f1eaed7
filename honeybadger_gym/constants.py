"""Every figure of the HoneyBadger 4.0 (MAB Robotics "hb40") and of the Gait in Eight setting.

This module is the single source of truth: the MJCF generator (:mod:`honeybadger_gym.model`),
the kinematics, the simulated env and the real-robot env all import from here, and nothing else
writes a figure of the robot again. Sources (``../shared/honeybadger_facts.md``): the Gait in Eight
paper (Bohlinger, Kinzel et al., 2025), MAB Robotics' Apache-2.0 model description of the hb40 and
the paper's released experiments. Where the sources disagree, the choice is noted beside the figure.

Frames: trunk frame x forward, y left, z up. Quaternions are (w, x, y, z). Angles in radians,
lengths in metres, masses in kg, inertias in kg m^2, torques in N m.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Final

import numpy as np

# --------------------------------------------------------------------------------------------
# Names and order
# --------------------------------------------------------------------------------------------
#: Legs in MAB's order: front right, front left, rear left, rear right.
LEG_NAMES: Final = ("fr", "fl", "rl", "rr")
#: Joints per leg: abduction (j0, about the trunk x axis), hip pitch (j1), knee (j2).
JOINTS_PER_LEG: Final = 3
#: The canonical joint order: the MJCF's qpos order, the action order and the command order.
JOINT_NAMES: Final = tuple(f"{leg}_j{j}" for leg in LEG_NAMES for j in range(JOINTS_PER_LEG))
NUM_JOINTS: Final = len(JOINT_NAMES)
#: Foot sites (and foot geoms) are named ``<leg>_foot``.
FOOT_NAMES: Final = tuple(f"{leg}_foot" for leg in LEG_NAMES)
TRUNK_BODY: Final = "trunk"
IMU_SITE: Final = "imu"
#: The trot's diagonal pairs, as leg indices: pair A (FR + RL) and pair B (FL + RR).
TROT_PAIRS: Final = ((0, 2), (1, 3))

ASSETS_DIR: Final = Path(__file__).resolve().parent / "assets"
ROBOT_XML: Final = ASSETS_DIR / "hb40.xml"
SCENE_XML: Final = ASSETS_DIR / "scene.xml"

# --------------------------------------------------------------------------------------------
# Kinematic tree (MAB model). Each body is placed in its parent by (position, quaternion); every
# joint turns about the x axis of its own body frame.
# --------------------------------------------------------------------------------------------
#: Hip link l0 in the trunk.
HIP_PLACEMENT: Final = {
    "fr": ((0.1375, -0.064, 0.0), (1.0, 0.0, 0.0, 0.0)),
    "fl": ((0.1375, 0.064, 0.0), (1.0, 0.0, 0.0, 0.0)),
    "rl": ((-0.1375, 0.064, 0.0), (0.0, 0.0, 0.0, -1.0)),
    "rr": ((-0.1375, -0.064, 0.0), (0.0, 0.0, 0.0, -1.0)),
}
#: Thigh link l1 in l0.
THIGH_PLACEMENT: Final = {
    "fr": ((0.0555, -0.0125, 0.0), (0.707107, 0.0, 0.0, -0.707107)),
    "fl": ((0.0555, 0.0125, 0.0), (0.707107, 0.0, 0.0, 0.707107)),
    "rl": ((0.0555, -0.0125, 0.0), (0.707107, 0.0, 0.0, -0.707107)),
    "rr": ((0.0555, 0.0125, 0.0), (0.707107, 0.0, 0.0, 0.707107)),
}
#: Calf link l2 in l1.
CALF_PLACEMENT: Final = {
    "fr": ((0.0584, -0.2, 0.0), (0.116034, 0.993245, 0.0, 0.0)),
    "fl": ((0.0584, 0.2, 0.0), (0.116034, -0.993245, 0.0, 0.0)),
    "rl": ((0.0584, 0.2, 0.0), (0.116034, -0.993245, 0.0, 0.0)),
    "rr": ((0.0584, -0.2, 0.0), (0.116034, 0.993245, 0.0, 0.0)),
}
#: Foot-sphere centre in l2.
FOOT_POSITION: Final = {
    "fr": (0.0054, -0.2, 0.0),
    "fl": (0.0054, 0.2, 0.0),
    "rl": (0.0054, 0.2, 0.0),
    "rr": (0.0054, -0.2, 0.0),
}
THIGH_LENGTH: Final = 0.200
CALF_LENGTH: Final = 0.200

# --------------------------------------------------------------------------------------------
# Masses and inertias (MAB model; total 6.172 + 4 x 1.607 = 12.60 kg, chosen over the paper's
# rounded 12 kg because it comes with the inertias). Centre of mass in the body's own frame.
# --------------------------------------------------------------------------------------------
TRUNK_MASS: Final = 6.172
TRUNK_INERTIA: Final = (0.028130, 0.034812, 0.054102)
HIP_MASS: Final = 0.630
HIP_INERTIA: Final = (0.000909, 0.000634, 0.000507)
HIP_INERTIA_QUAT: Final = (0.5, 0.5, 0.5, 0.5)
HIP_COM: Final = {"fr": (0.0557, 0.016, 0.0), "rl": (0.0557, 0.016, 0.0),
                  "fl": (0.0557, -0.016, 0.0), "rr": (0.0557, -0.016, 0.0)}
THIGH_MASS: Final = 0.840
THIGH_INERTIA: Final = (0.003121, 0.002908, 0.000784)
THIGH_INERTIA_QUAT: Final = (0.707107, 0.707107, 0.0, 0.0)
THIGH_COM: Final = {"fr": (0.031, -0.0164, -0.003), "rr": (0.031, -0.0164, -0.003),
                    "fl": (0.031, 0.0164, -0.003), "rl": (0.031, 0.0164, -0.003)}
CALF_MASS: Final = 0.137
CALF_INERTIA: Final = (0.000863, 0.000855, 0.000018)
CALF_INERTIA_QUAT: Final = (0.707107, 0.707107, 0.0, 0.0)
CALF_COM: Final = {"fr": (0.001, -0.104, -0.003), "rr": (0.001, -0.104, -0.003),
                   "fl": (0.001, 0.104, -0.003), "rl": (0.001, 0.104, -0.003)}
TOTAL_MASS: Final = TRUNK_MASS + 4 * (HIP_MASS + THIGH_MASS + CALF_MASS)

# --------------------------------------------------------------------------------------------
# Collision shapes (MAB model) and contact figures
# --------------------------------------------------------------------------------------------
TRUNK_BOX_HALF_SIZE: Final = (0.135, 0.089, 0.05)
THIGH_MOTOR_RADIUS: Final = 0.05
THIGH_MOTOR_HALF_LENGTH: Final = 0.055
CALF_RADIUS: Final = 0.015
CALF_HALF_LENGTH: Final = 0.1
FOOT_RADIUS: Final = 0.021
#: Sliding friction: the paper's experiments used 1.1 (the MAB model 0.9); we follow the paper.
FRICTION: Final = 1.1
CONTACT_SOLREF: Final = (0.005, 1.0)
CONDIM: Final = 3

# --------------------------------------------------------------------------------------------
# Joints and drives
# --------------------------------------------------------------------------------------------
#: Joint ranges in canonical order (rad).
JOINT_RANGE: Final = {
    "fr": ((-1.5708, 1.5708), (-1.5708, 1.5708), (-2.53, 0.0)),
    "fl": ((-1.5708, 1.5708), (-1.5708, 1.5708), (0.0, 2.53)),
    "rl": ((-1.5708, 1.5708), (-1.5708, 1.5708), (0.0, 2.53)),
    "rr": ((-1.5708, 1.5708), (-1.5708, 1.5708), (-2.53, 0.0)),
}
JOINT_LOWER: Final = np.array([JOINT_RANGE[leg][j][0] for leg in LEG_NAMES for j in range(3)])
JOINT_UPPER: Final = np.array([JOINT_RANGE[leg][j][1] for leg in LEG_NAMES for j in range(3)])
#: Joint drive figures (MAB model).
JOINT_ARMATURE: Final = 0.0091
JOINT_DAMPING: Final = 0.1
JOINT_FRICTIONLOSS: Final = 0.51
#: Motor torque limit. Peak is 18 N m (paper), the MAB model uses 15; the paper's experiments
#: used 16, which we follow.
TORQUE_LIMIT: Final = 16.0
PEAK_TORQUE: Final = 18.0
#: Joint PD gains used on the robot and in the CPG simulation (paper).
KP: Final = 60.0
KD: Final = 3.0
#: The gains and the torque limit either env accepts, (min, max), both inclusive (N m / rad, N m s / rad, N m).
#: Our choice: a stiffness beyond 200 (over three times the paper's) or a damping beyond 20 makes the drives'
#: 1 kHz PD law ring on this robot's joint inertia; a torque limit above the motors' peak is no limit at all.
KP_RANGE: Final = (0.0, 200.0)
KD_RANGE: Final = (0.0, 20.0)
TORQUE_LIMIT_RANGE: Final = (0.0, PEAK_TORQUE)

# --------------------------------------------------------------------------------------------
# Standing pose
# --------------------------------------------------------------------------------------------
#: MAB "home" keyframe, per leg (j0, j1, j2).
NOMINAL_LEG_POSE: Final = {
    "fr": (0.05, 0.7, -1.4),
    "fl": (-0.05, -0.7, 1.4),
    "rl": (0.05, -0.7, 1.4),
    "rr": (-0.05, 0.7, -1.4),
}
NOMINAL_JOINT_POS: Final = np.array([q for leg in LEG_NAMES for q in NOMINAL_LEG_POSE[leg]])
#: Trunk height of the home keyframe: all four foot spheres just touch the ground.
HOME_TRUNK_HEIGHT: Final = 0.3139
#: Spawn height of the paper's experiments (a 2 mm drop onto the feet).
SPAWN_TRUNK_HEIGHT: Final = 0.316
#: IMU site: 0.049 m ahead of the trunk origin on its x axis (MAB model).
IMU_POSITION: Final = (0.049, 0.0, 0.0)

# --------------------------------------------------------------------------------------------
# Sensor noise (standard deviations, MAB model)
# --------------------------------------------------------------------------------------------
NOISE_JOINT_POS: Final = 6.37e-4
NOISE_JOINT_VEL: Final = 0.38
NOISE_JOINT_TORQUE: Final = 0.00518
NOISE_GYRO: Final = 0.1565
NOISE_ACCELEROMETER: Final = 0.00134

# --------------------------------------------------------------------------------------------
# Control (paper)
# --------------------------------------------------------------------------------------------
CONTROL_FREQUENCY: Final = 40.0
PHYSICS_DT: Final = 0.005
#: JTP: maximum joint offset phi per leg joint (j0, j1, j2), rad.
JTP_ACTION_SCALE: Final = (0.2, 0.4, 0.4)
#: CPG: trot frequency (2.0 Hz in simulation, 1.75 Hz on the robot) and maximum foot height h.
CPG_FREQUENCY: Final = 2.0
CPG_FREQUENCY_ROBOT: Final = 1.75
CPG_FOOT_HEIGHT: Final = 0.15
#: CPG: bound of the policy's Cartesian offset per foot (x, y, z), m, for the forward tasks (TrackX,
#: MaxX). Our choice (the paper gives no figure). x: a 2 Hz sine of +-0.12 m through the One-Euro
#: filter walks at 0.70 m/s (0.10 m: 0.59, 0.08: 0.45; results/notebook.md). y and z are small
#: because random offsets in a larger box topple the trot: uniformly random actions (the first
#: 1,000 training steps) fell in 8 of 8 episodes with the earlier (0.15, 0.08, 0.06) and in 6 of 16
#: with this box; the released code's joint-space offsets of +-(0.15, 0.15, 0.10) rad are about
#: +-(0.05, 0.045, 0.03) m at the feet, smaller still.
CPG_OFFSET_BOUND: Final = (0.12, 0.03, 0.02)
#: CPG: the offset box of the omnidirectional task (TrackXY), m. Our choice: walking sideways needs a
#: stride across, so y is twice the forward tasks'; a wider y box toppled the trot more often at the
#: same tracking error (the docs' research log).
CPG_OFFSET_BOUND_OMNI: Final = (0.12, 0.06, 0.02)
#: CPG with ``cpg_offset_space="joint"``: the released experiments' joint-space offset bound per leg (j0, j1, j2),
#: rad, added after the IK (every task).
CPG_JOINT_OFFSET_BOUND: Final = (0.15, 0.15, 0.10)
#: One-Euro filter (paper): mincutoff (Hz), beta, dcutoff (Hz).
ONE_EURO_MINCUTOFF: Final = 2.5
ONE_EURO_BETA: Final = 0.1
ONE_EURO_DCUTOFF: Final = 100.0
#: Low-pass filter cut-off (the paper's table: mincutoff 0.4), Hz.
LOW_PASS_CUTOFF: Final = 0.4
#: Randomised action delay range in simulation (s); whole physics substeps are drawn from it.
ACTION_DELAY_RANGE: Final = (0.0, 0.020)

# --------------------------------------------------------------------------------------------
# Tasks, rewards, termination (paper)
# --------------------------------------------------------------------------------------------
#: v-bar: the TrackX target, and the normaliser of MaxX's reward (m/s).
TARGET_VELOCITY: Final = 0.5
#: The v-bar a TrackX policy may be given while it runs (``env.unwrapped.set_command``), m/s. Our choice: the task's
#: reward pays v-bar to 2 v-bar and needs v-bar > 0 (TrackX cannot stand still: a stop command is TrackXY's); a policy
#: trained at TARGET_VELOCITY has seen no other, so this is for trying it out.
TRACK_X_COMMAND_RANGE: Final = (0.1, 1.0)
#: TrackXY: v_x, v_y each from U(-0.5, 0.5).
OMNI_VELOCITY_RANGE: Final = (-0.5, 0.5)
#: Reward coefficients: r = max(r_task + r_yaw + r_upright + r_energy, 0) with
#: r_yaw = -c_yaw |omega_z|, r_upright = -c_upright (roll^2 + pitch^2), r_energy = -c_energy sum(tau^2).
REWARD_YAW: Final = {"track_x": 0.1, "max_x": 0.1, "track_xy": 0.5}
REWARD_UPRIGHT: Final = 10.0
REWARD_ENERGY: Final = 3e-4
#: The registered envs' reward scale: the released experiments multiplied the reward by 10 before the max(., 0)
#: clip. With the temperature starting at 1.0 it lets the task, not the entropy bonus, drive the first updates. The
#: env classes' own default, 1, is the paper's formula as written.
REGISTERED_REWARD_SCALE: Final = 10.0
#: Falls: roll or pitch beyond 30 deg, trunk angular speed above 4 rad/s, trunk contact.
FALL_TILT: Final = math.radians(30.0)
FALL_ANGULAR_SPEED: Final = 4.0
#: Safety trigger: a joint within 5 deg of its limit.
JOINT_LIMIT_MARGIN: Final = math.radians(5.0)
EPISODE_SECONDS_SIM: Final = 10.0
EPISODE_SECONDS_ROBOT: Final = 20.0
MAX_EPISODE_STEPS: Final = int(round(EPISODE_SECONDS_SIM * CONTROL_FREQUENCY))
#: Evaluations: the control steps of an episode's start from standing (its first second) that a steady speed leaves out.
STARTUP_STEPS: Final = int(round(1.0 * CONTROL_FREQUENCY))
#: Omnidirectional curriculum (appendix): bins per half circle, and the fraction of the target
#: velocity an episode must reach to open the next bin. "Reaches" is read as: the velocity along the
#: command, averaged over a sliding window of CURRICULUM_WINDOW_S (1 s, four to five gait cycles, so
#: that the trot's own speed ripple does not count), gets to the fraction at some point of the episode
#: (the whole episode's mean, start-up included, hardly ever opens a bin).
CURRICULUM_BINS_PER_HALF: Final = 4
CURRICULUM_SUCCESS_FRACTION: Final = 0.95
CURRICULUM_WINDOW_S: Final = 1.0

# --------------------------------------------------------------------------------------------
# Observation scales (our choice; each block is multiplied by its scale, none is clipped)
# --------------------------------------------------------------------------------------------
OBSERVATION_SCALES: Final = {
    "joint_pos": 1.0,  # q - q_nominal, rad
    "joint_vel": 0.1,  # rad/s
    "prev_action": 1.0,  # already in [-1, 1]
    "linear_acceleration": 0.1,  # m/s^2, as an IMU measures it (gravity included)
    "angular_acceleration": 0.01,  # rad/s^2
    "linear_velocity": 1.0,  # m/s, body frame
    "angular_velocity": 0.25,  # rad/s, body frame
    "command": 1.0,  # m/s
    "gravity": 1.0,  # unit vector, body frame
    "cpg_phase": 1.0,  # in [0, 1) ("sin_cos": in [-1, 1])
}

# --------------------------------------------------------------------------------------------
# The real robot and its digital twin: rates, time-outs, topics (ROS 2)
# --------------------------------------------------------------------------------------------
#: The robot's sensor streams (``/joint_states`` and ``/imu``), Hz; the twin publishes at this rate.
SENSOR_RATE: Final = 200.0
#: The drives run their PD law at this rate (Hz); so does the twin's physics.
DRIVE_RATE: Final = 1000.0
#: A state older than this (nothing new on a sensor stream) is a safety trigger (s).
STALE_STATE_TIMEOUT: Final = 0.100
#: The stale timeout the real env accepts, (min, max) (s): above a second a robot whose link is lost walks blind
#: for longer than a stride of recovery allows.
STALE_STATE_TIMEOUT_RANGE: Final = (0.001, 1.0)
#: A sensor stream slower than this is a safety trigger (Hz), measured over SENSOR_RATE_WINDOW. Our choice: half the
#: robot's SENSOR_RATE, and twice the control rate, so that every 40 Hz tick has readings newer than the last tick's.
MIN_SENSOR_RATE: Final = 100.0
#: The window over which a sensor stream's rate is measured (s).
SENSOR_RATE_WINDOW: Final = 0.5
#: An IMU quaternion whose norm is off 1 by more than this is refused, and is a safety trigger; within it, it is
#: renormalised. An AHRS sends unit quaternions to float precision; a norm of 0.5 or 2 (or 0) is a fault, and read as
#: it is, a norm-0.5 quaternion of a robot rolled 45 deg reads as 10.8 deg.
QUATERNION_NORM_TOLERANCE: Final = 0.01
#: A stream found stale gets this much longer to deliver before it is a safety trigger (s): silence must last,
#: not be the env's own process (or the whole machine) waking up late before the robot's next reading is in.
#: A link lost is seen within STALE_STATE_TIMEOUT + STALE_STATE_GRACE.
STALE_STATE_GRACE: Final = 0.020
#: The robot side (the twin) goes to damping by itself when no command came for this long (s).
COMMAND_TIMEOUT: Final = 0.100
#: Damping mode: zero stiffness, this damping, no feed-forward (N m s / rad). Our choice: the
#: drives' kd, enough to let a standing robot sink slowly instead of dropping.
DAMPING_KD: Final = 3.0
#: The damping gain the real env accepts, (min, max) (N m s / rad): zero damping drops the robot.
DAMPING_KD_RANGE: Final = (0.1, KD_RANGE[1])
#: Roll or pitch beyond this on the robot is a safety trigger (rad); falls use FALL_TILT.
SAFETY_TILT: Final = FALL_TILT
#: A trunk angular speed beyond this on the robot is a safety trigger (rad/s).
SAFETY_ANGULAR_SPEED: Final = FALL_ANGULAR_SPEED
#: A measured joint torque beyond this is a safety trigger (N m): the motors' peak.
SAFETY_TORQUE: Final = PEAK_TORQUE
#: The twin's "crouch" reset: the legs folded flat under the trunk, per leg (j0, j1, j2), mirrored as
#: NOMINAL_LEG_POSE. Our choice: the twin places the robot there and lets it settle in damping for
#: CROUCH_SETTLE_TIME, so it rests as a robot set down with its drives damping: trunk upright at about
#: 0.055 m on its folded legs, knees on their j2 = 0 stops (inside JOINT_LIMIT_MARGIN).
CROUCH_LEG_POSE: Final = {
    "fr": (0.05, 0.0, -0.2),
    "fl": (-0.05, 0.0, 0.2),
    "rl": (0.05, 0.0, 0.2),
    "rr": (-0.05, 0.0, -0.2),
}
CROUCH_JOINT_POS: Final = np.array([q for leg in LEG_NAMES for q in CROUCH_LEG_POSE[leg]])
#: Physics time the twin lets a crouch settle in damping, fast-forwarded (s).
CROUCH_SETTLE_TIME: Final = 2.0
#: After a reset the robot stands up by interpolating its joint targets to the nominal pose over this (s).
STAND_UP_DURATION: Final = 1.5
#: Real-robot episodes: 20 s at 40 Hz.
MAX_EPISODE_STEPS_ROBOT: Final = int(round(EPISODE_SECONDS_ROBOT * CONTROL_FREQUENCY))
#: Default ROS 2 topics (each is a keyword of the real env and of the twin).
TOPIC_JOINT_STATES: Final = "/joint_states"
TOPIC_IMU: Final = "/imu"
#: Position targets for the 12 joints, canonical order (std_msgs/msg/Float64MultiArray, the
#: ros2_control forward command controller's convention).
TOPIC_POSITION_COMMAND: Final = "/forward_position_controller/commands"
#: Per-joint position, velocity, effort, kp, kd (honeybadger_msgs/msg/JointCommand, shipped as a
#: .msg file); damping is sent on it as kp = 0, kd = DAMPING_KD.
TOPIC_JOINT_COMMAND: Final = "/honeybadger/joint_command"
#: Velocity commands for a running policy (geometry_msgs/msg/Twist: linear.x, linear.y, body frame), as ROS 2's
#: teleop and navigation tools publish them.
TOPIC_VELOCITY_COMMAND: Final = "/cmd_vel"
#: A velocity-command topic silent for longer than this means a zero command (s).
VELOCITY_COMMAND_TIMEOUT: Final = 0.5
#: Reset requests to the twin (std_msgs/msg/String, one of RESET_POSES).
TOPIC_RESET: Final = "/honeybadger/reset"
#: The poses a reset request may ask for: "crouch" (trunk on the ground, legs folded, as an operator
#: sets the robot down) or "stand" (the home keyframe).
RESET_POSES: Final = ("crouch", "stand")
#: The twin's ground truth (nav_msgs/msg/Odometry: world pose, body-frame twist); not on the robot.
TOPIC_TRUTH: Final = "/honeybadger/debug/odometry"
#: The twin's drive mode (std_msgs/msg/String: "damping", "position" or "joint_command"), sent on change
#: and kept for late readers; not on the robot.
TOPIC_MODE: Final = "/honeybadger/debug/mode"
#: The twin's counters (std_msgs/msg/String holding JSON: mode, rejected commands, lag, ...); not on the robot.
TOPIC_STATUS: Final = "/honeybadger/debug/status"
#: On-robot sessions, thread priorities (Linux niceness, relative to the process's): the control loop
#: runs at -5 when permitted (CAP_SYS_NICE or RLIMIT_NICE; it uses ~5% of a core) and the learner at +5,
#: so that the OS gives the loop a CPU first whenever both want one. Measured on the shared 2-core machine
#: (1,000 steps against the twin, load average 3.2): 0, 1, 2 and 0 overrun ticks in four runs with both,
#: 0, 9, 18 and 0 with the learner's alone.
ONROBOT_LOOP_NICE: Final = -5
ONROBOT_LEARNER_NICE: Final = 5
#: On-robot sessions: env steps between two checkpoints (25 s at 40 Hz; a crash loses at most this), and
#: how many checkpoints a session keeps.
ONROBOT_CHECKPOINT_EVERY: Final = 1000
ONROBOT_KEEP_CHECKPOINTS: Final = 3
#: On-robot sessions: when the learner's updates take longer than a tick, it falls behind the loop; between two
#: episodes the session waits for it (the robot in damping) for at most this long (s) per wait, and puts a robot
#: that is still standing (the episode ran to its time limit) down only when more than this many updates (1 s of
#: steps at UTD 1) are owed.
ONROBOT_CATCH_UP_LIMIT: Final = 60.0
ONROBOT_CATCH_UP_LAG: Final = 40

# ------------------------------------------------------------------------------------- domain randomisation
#: Domain randomisation of the sim env (``domain_randomization=``), the released experiments' presets: uniform
#: ranges (min, max), drawn at each reset from the env's seeded generator. Keys:
#:
#: - ``friction``: tangential friction of the ground and the feet (one draw for both);
#: - ``torsional_friction_ground`` / ``torsional_friction_feet``; ``rolling_friction`` (ground and feet, one draw);
#: - ``contact_stiffness`` / ``contact_damping``: MuJoCo's direct ``solref`` (-stiffness, -damping) of the ground and
#:   the feet;
#: - ``gravity`` (m/s^2); ``added_mass``: kg on the trunk, its inertia scaled with it; ``com_shift``: m on each axis
#:   of the trunk's centre of mass; ``foot_radius`` (m);
#: - ``joint_damping``, ``joint_armature``, ``joint_stiffness``, ``joint_frictionloss``: one draw each, every joint;
#: - ``motor_strength`` (a factor on the drives' torque and its limit), ``kp_factor``, ``kd_factor``: one draw each,
#:   times a per-motor ``motor_asymmetry`` factor drawn for each of the three;
#: - ``joint_offset``: rad per motor, the encoder's calibration error (the drive holds and the observation reads
#:   the measured angle, the true one plus the offset);
#: - ``push_velocity``: m/s on each axis of the trunk's velocity, pushed at random times (a push per
#:   ``push_interval`` s on average); a push adds the draw with probability 1/2, else sets the velocity to the
#:   draw times ``push_factor``. ``push_interval`` and ``push_factor`` are numbers, not ranges.
#:
#: "hard" widens the drives' factors, the offsets and the pushes; the rest is as "default". The paper's runs used
#: none. ``push_interval`` is ours (the facts give the pushes' size, not their rate).
DOMAIN_RANDOMIZATION: Final = {
    "default": {
        "friction": (0.8, 1.2),
        "torsional_friction_ground": (0.003, 0.007),
        "torsional_friction_feet": (0.018, 0.022),
        "rolling_friction": (8e-5, 1.2e-4),
        "contact_stiffness": (900.0, 1100.0),
        "contact_damping": (72.0, 88.0),
        "gravity": (9.51, 10.11),
        "added_mass": (-1.0, 1.0),
        "com_shift": (-0.003, 0.003),
        "foot_radius": (0.019, 0.021),
        "joint_damping": (0.0, 0.2),
        "joint_armature": (0.008, 0.02),
        "joint_stiffness": (0.0, 0.2),
        "joint_frictionloss": (0.0, 0.4),
        "motor_strength": (0.9, 1.1),
        "kp_factor": (0.9, 1.1),
        "kd_factor": (0.9, 1.1),
        "motor_asymmetry": (0.98, 1.02),
        "joint_offset": (-0.01, 0.01),
        "push_velocity": (-0.3, 0.3),
        "push_factor": 1.1,
        "push_interval": 4.0,
    },
}
DOMAIN_RANDOMIZATION["hard"] = {
    **DOMAIN_RANDOMIZATION["default"],
    "motor_strength": (0.5, 1.5),
    "kp_factor": (0.5, 1.5),
    "kd_factor": (0.5, 1.5),
    "motor_asymmetry": (0.95, 1.05),
    "joint_offset": (-0.05, 0.05),
    "push_velocity": (-1.0, 1.0),
    "push_factor": 1.5,
}
#: The keys of a randomisation that are numbers, not (min, max) ranges.
DOMAIN_RANDOMIZATION_SCALARS: Final = ("push_factor", "push_interval")

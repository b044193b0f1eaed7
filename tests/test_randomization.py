"""Domain randomisation of the sim env: each draw lands in the model, nothing leaks into an env without it."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import honeybadger_gym  # noqa: F401
from honeybadger_gym import constants as C
from honeybadger_gym.sim.randomization import _FIELDS, DomainRandomization, randomization_ranges


def make(env_id="HoneyBadger-TrackX-JTP-v0", **kwargs):
    return gym.make(env_id, **kwargs).unwrapped


def model_fields(model):
    derived = ("dof_invweight0", "body_invweight0", "body_subtreemass")  # what mj_setConst recomputes
    return {**{field: getattr(model, field).copy() for field in (*_FIELDS, *derived)},
            "gravity": model.opt.gravity.copy()}


def test_without_randomisation_the_model_is_the_nominal_one_bit_for_bit():
    plain, randomised = make(), make(domain_randomization="hard")
    assert plain.randomization is None
    nominal = model_fields(plain.model)
    randomised.reset(seed=3)
    changed = model_fields(randomised.model)
    assert any(not np.array_equal(changed[k], nominal[k]) for k in nominal)  # the draw did change it
    randomised.randomization.apply(randomised.model, {}, randomised.control_dt, randomised.data)  # nominal again
    for key, value in model_fields(randomised.model).items():
        np.testing.assert_array_equal(value, nominal[key], err_msg=key)
    # and a plain env's episode carries no randomisation at all
    _, info = plain.reset(seed=0)
    _, _, _, _, step_info = plain.step(np.zeros(12))
    assert "domain_randomization" not in info and "push" not in step_info


def test_each_draw_is_written_into_the_model_from_the_nominal_figures():
    env = make(domain_randomization="default")
    nominal = model_fields(make().model)
    m = env.model
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name) for name in C.FOOT_NAMES]
    trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, C.TRUNK_BODY)
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        draw = info["domain_randomization"]
        ranges = C.DOMAIN_RANDOMIZATION["default"]
        for key, value in draw.items():
            low, high = ranges[key]
            assert np.all((np.asarray(value) >= low) & (np.asarray(value) <= high)), key
        assert m.geom_friction[floor, 0] == draw["friction"] and np.all(m.geom_friction[feet, 0] == draw["friction"])
        assert m.geom_friction[floor, 1] == draw["torsional_friction_ground"]
        assert np.all(m.geom_friction[feet, 1] == draw["torsional_friction_feet"])
        np.testing.assert_array_equal(m.geom_solref[feet], [[-draw["contact_stiffness"], -draw["contact_damping"]]] * 4)
        assert m.opt.gravity[2] == -draw["gravity"]
        mass = nominal["body_mass"][trunk]
        assert m.body_mass[trunk] == pytest.approx(mass + draw["added_mass"])
        np.testing.assert_allclose(m.body_inertia[trunk], nominal["body_inertia"][trunk] * (mass + draw["added_mass"])
                                   / mass)
        np.testing.assert_allclose(m.body_ipos[trunk], nominal["body_ipos"][trunk] + draw["com_shift"])
        assert np.all(m.geom_size[feet, 0] == draw["foot_radius"])
        assert np.all(m.dof_damping[6:] == draw["joint_damping"]) and np.all(m.dof_damping[:6] == 0)
        assert np.all(m.dof_frictionloss[6:] == draw["joint_frictionloss"])
        strength = draw["motor_strength"] * np.asarray(draw["motor_asymmetry"][0])
        kp = C.KP * draw["kp_factor"] * np.asarray(draw["motor_asymmetry"][1])
        kd = C.KD * draw["kd_factor"] * np.asarray(draw["motor_asymmetry"][2])
        np.testing.assert_allclose(m.actuator_gainprm[:, 0], strength * kp)
        np.testing.assert_allclose(m.actuator_biasprm[:, 2], -strength * kd)
        np.testing.assert_allclose(m.actuator_forcerange[:, 1], strength * C.TORQUE_LIMIT)
        # the solver's inverse weights follow the new mass (mj_setConst), as a model compiled with it would have them
        assert not np.array_equal(m.dof_invweight0, make().model.dof_invweight0)
        # the trunk not touched by anything but the draw: the other bodies keep their masses
        np.testing.assert_array_equal(np.delete(m.body_mass, trunk), np.delete(nominal["body_mass"], trunk))


def test_the_draws_come_from_the_envs_seeded_generator():
    a, b = make(domain_randomization="default"), make(domain_randomization="default")
    assert a.reset(seed=7)[1]["domain_randomization"] == b.reset(seed=7)[1]["domain_randomization"]
    assert a.reset(seed=8)[1]["domain_randomization"] != b.reset(seed=7)[1]["domain_randomization"]


def test_a_joint_offset_is_what_the_encoder_reads_and_the_drive_holds():
    """The observation reads the true angle plus the offset, and the drive's PD acts on that measured angle."""
    env = make(domain_randomization={"joint_offset": (0.04, 0.04)})
    env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(0.3 * np.ones(12))
    q, dq = env.data.qpos[7:].copy(), env.data.qvel[6:].copy()
    np.testing.assert_allclose(obs[:12], q + 0.04 - C.NOMINAL_JOINT_POS, atol=1e-12)
    mujoco.mj_forward(env.model, env.data)
    expected = np.clip(C.KP * (env.data.ctrl - (q + 0.04)) - C.KD * dq, -C.TORQUE_LIMIT, C.TORQUE_LIMIT)
    np.testing.assert_allclose(env.data.actuator_force, expected, atol=1e-9)
    plain = make()
    plain.reset(seed=0)
    plain.step(0.3 * np.ones(12))
    mujoco.mj_forward(plain.model, plain.data)
    q0 = plain.data.qpos[7:]
    np.testing.assert_allclose(plain.data.actuator_force, np.clip(C.KP * (plain.data.ctrl - q0) - C.KD
                                                                  * plain.data.qvel[6:], -16, 16), atol=1e-9)


def test_a_weaker_motor_is_capped_at_its_share_of_the_torque_limit():
    env = make(domain_randomization={"motor_strength": (0.25, 0.25)})
    env.reset(seed=0)
    peak = 0.0
    for k in range(80):
        action = np.where(np.arange(12) % 3 == 2, 1.0 if (k // 10) % 2 else -1.0, 0.0)  # the knees bang
        _, _, terminated, _, _ = env.step(action)
        peak = max(peak, float(np.abs(env.data.actuator_force).max()))
        if terminated:
            break
    assert 0.25 * C.TORQUE_LIMIT * 0.9 < peak <= 0.25 * C.TORQUE_LIMIT + 1e-9


def test_a_push_adds_to_or_sets_the_trunk_velocity():
    env = make(domain_randomization={"push_velocity": (0.5, 0.5), "push_factor": 2.0, "push_interval": 0.025})
    env.reset(seed=0)
    randomization = env.randomization
    assert randomization.push_probability == pytest.approx(1.0)  # one push per step at a 0.025 s interval
    rng = np.random.default_rng(0)
    outcomes = set()
    for _ in range(20):
        env.data.qvel[:3] = (0.1, -0.2, 0.0)
        push = randomization.push(rng, env.data)
        assert push == [0.5, 0.5, 0.5]
        velocity = env.data.qvel[:3].copy()
        if np.allclose(velocity, (0.6, 0.3, 0.5)):
            outcomes.add("added")
        else:
            np.testing.assert_allclose(velocity, (1.0, 1.0, 1.0))
            outcomes.add("set")
    assert outcomes == {"added", "set"}
    _, _, _, _, info = env.step(np.zeros(12))
    assert info["push"] == [0.5, 0.5, 0.5]


@pytest.mark.parametrize("spec, message", [
    ("medium", "unknown domain_randomization preset 'medium'"),
    ({"frction": (0.8, 1.2)}, r"unknown domain_randomization key\(s\) \['frction'\]"),
    ({"gravity": (10.0, 9.0)}, "min 10.0 is above max 9.0"),
    ({"gravity": 9.81}, r"must be a range \(min, max\)"),
    ({"friction": (float("nan"), 1.0)}, "must be finite"),
    ({"contact_stiffness": (900.0, 1100.0)}, "come together"),
    ({"push_velocity": (-0.3, 0.3), "push_interval": 0.0}, "positive number"),
    ({"push_factor": 1.1}, "need push_velocity"),
    ({"added_mass": (-7.0, 0.0)}, "mass above 0"),
    ({"motor_strength": (0.0, 1.0)}, "above 0"),
])
def test_a_bad_randomisation_is_refused_naming_the_problem(spec, message):
    with pytest.raises(ValueError, match=message):
        randomization_ranges(spec)
    with pytest.raises(ValueError, match=message):
        make(domain_randomization=spec)


def test_the_presets_are_the_releases_and_hard_widens_only_the_drives_offsets_and_pushes():
    default, hard = C.DOMAIN_RANDOMIZATION["default"], C.DOMAIN_RANDOMIZATION["hard"]
    assert default["friction"] == (0.8, 1.2) and default["gravity"] == (9.51, 10.11)
    differ = {key for key in default if default[key] != hard[key]}
    assert differ == {"motor_strength", "kp_factor", "kd_factor", "motor_asymmetry", "joint_offset", "push_velocity",
                      "push_factor"}
    for spec in ("default", "hard"):
        DomainRandomization(make().model, spec, C.KP, C.KD, C.TORQUE_LIMIT)  # both build on the shipped model

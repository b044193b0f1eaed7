"""Simulated (MuJoCo) and real (ROS 2) HoneyBadger 4.0 quadruped environments of Gait in Eight.

Importing the package registers the simulated envs with Gymnasium::

    import gymnasium as gym, honeybadger_gym
    env = gym.make("HoneyBadger-TrackXY-CPG-v0")

=============================  ==========  ======================  ===================
id                             task        control                 obs / action
=============================  ==========  ======================  ===================
HoneyBadger-TrackX-JTP-v0      track_x     joint target offsets    53 / 12
HoneyBadger-TrackX-CPG-v0      track_x     CPG foot offsets        55 / 12
HoneyBadger-MaxX-JTP-v0        max_x       joint target offsets    53 / 12
HoneyBadger-MaxX-CPG-v0        max_x       CPG foot offsets        55 / 12
HoneyBadger-TrackXY-JTP-v0     track_xy    joint target offsets    53 / 12
HoneyBadger-TrackXY-CPG-v0     track_xy    CPG foot offsets        55 / 12
=============================  ==========  ======================  ===================

and the real robot's (over ROS 2; :class:`honeybadger_gym.real.env.HoneyBadgerRealEnv`), with the same
spaces and 20 s episodes: ``HoneyBadger-Real-{TrackX,MaxX,TrackXY}-{JTP,CPG}-v0``::

    env = gym.make("HoneyBadger-Real-TrackX-CPG-v0", transport_kwargs={"domain_id": 0}, operator="console")

A registered env's keywords beyond its task and control (:func:`registered_kwargs`) are the recommended setting's
(the docs' Settings page): the release's reward scale of 10 on every env, MaxX-JTP's filter starting at the
standing pose, and TrackXY-JTP's curriculum. Any of them given to ``gym.make`` replaces it.
"""

from gymnasium.envs.registration import register, registry

from honeybadger_gym import constants
from honeybadger_gym.tasks import TASK_IDS

__version__ = "0.1.0"

#: What the recommended setting adds to a task and control's env keywords (``zoo_configs/crossq.yml``'s studies:
#: the research log). Sim and robot alike.
_TASK_CONTROL_KWARGS: dict[tuple[str, str], dict] = {
    # a jump from standing reaches the joints over a few steps: no eval fall in 20 seeds against 2, 1.45 m/s vs 1.39
    ("max_x", "jtp"): {"action_filter_kwargs": {"start": "zero"}},
    ("track_xy", "jtp"): {"curriculum": True},  # the paper's JTP fails at the omnidirectional task without it
}


def registered_kwargs(task: str, control: str) -> dict:
    """The keywords a registered env of a task and control is made with, besides ``task`` and ``control``.

    :param task: ``"track_x"``, ``"max_x"`` or ``"track_xy"``
    :param control: ``"jtp"`` or ``"cpg"``
    :return: a new dict (the reward scale, and the task and control's own figures)
    """
    extra = _TASK_CONTROL_KWARGS.get((task, control), {})
    return {"reward_scale": constants.REGISTERED_REWARD_SCALE,
            **{key: dict(value) if isinstance(value, dict) else value for key, value in extra.items()}}


#: The registered simulated env ids.
SIM_ENV_IDS: tuple[str, ...] = tuple(
    f"HoneyBadger-{task_id}-{control.upper()}-v0" for task_id in TASK_IDS.values() for control in ("jtp", "cpg")
)

#: The registered real-robot env ids.
REAL_ENV_IDS: tuple[str, ...] = tuple(env_id.replace("HoneyBadger-", "HoneyBadger-Real-") for env_id in SIM_ENV_IDS)

for _task, _task_id in TASK_IDS.items():
    for _control in ("jtp", "cpg"):
        for _prefix, _entry, _steps in (
            ("HoneyBadger", "honeybadger_gym.sim:HoneyBadgerSimEnv", constants.MAX_EPISODE_STEPS),
            ("HoneyBadger-Real", "honeybadger_gym.real.env:HoneyBadgerRealEnv", constants.MAX_EPISODE_STEPS_ROBOT),
        ):
            _env_id = f"{_prefix}-{_task_id}-{_control.upper()}-v0"
            if _env_id not in registry:
                register(id=_env_id, entry_point=_entry, max_episode_steps=_steps,
                         kwargs={"task": _task, "control": _control, **registered_kwargs(_task, _control)})

__all__ = ["REAL_ENV_IDS", "SIM_ENV_IDS", "constants", "registered_kwargs"]

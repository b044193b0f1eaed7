"""Control architectures (JTP, CPG), action filters and the joint PD law, shared by sim and robot."""

from honeybadger_gym.control.cpg import CPGController, TrotCPG, foot_height
from honeybadger_gym.control.filters import FILTER_STARTS, FILTERS, LowPassFilter, NoFilter, OneEuroFilter, make_filter
from honeybadger_gym.control.jtp import JTPController
from honeybadger_gym.control.pd import pd_torque

__all__ = [
    "CPGController",
    "FILTERS",
    "FILTER_STARTS",
    "JTPController",
    "LowPassFilter",
    "NoFilter",
    "OneEuroFilter",
    "TrotCPG",
    "foot_height",
    "make_filter",
    "pd_torque",
]

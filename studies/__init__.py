"""Diagnostic studies behind the research log: not part of the package, run from the checkout's root.

    python -m studies.open_loop_gait --env HoneyBadger-MaxX-JTP-v0 --fix f=5.0
    python -m studies.clone_gait
    python -m studies.policy_gait MODEL.zip --env HoneyBadger-MaxX-JTP-v0
    python -m studies.action_amplitude --models MODEL.zip
    python -m studies.tracking_breakdown MODEL.zip

Their shared helpers are in :mod:`studies.common`; the open-loop gait families in :mod:`honeybadger_gym.gaits`.
"""

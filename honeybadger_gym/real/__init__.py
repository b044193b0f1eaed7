"""The real HoneyBadger over ROS 2: transports, the real-robot env, and what the twin shares with it."""

from __future__ import annotations

import inspect
from typing import Any

from honeybadger_gym.real.transport import Transport

#: The transport backends :func:`make_transport` knows.
TRANSPORTS = ("dds", "ros2")


def make_transport(name: str | Transport, **kwargs: Any) -> Transport:
    """Build a transport by name (each backend is imported only when asked for).

    :param name: ``"dds"`` (:class:`~honeybadger_gym.real.dds.DDSTransport`, Cyclone DDS, no ROS
        install needed) or ``"ros2"`` (:class:`~honeybadger_gym.real.ros2.ROS2Transport`, rclpy); a
        ready :class:`~honeybadger_gym.real.transport.Transport` is returned as it is.
    :param kwargs: the backend's keywords (``domain_id``, topic names, ``sensor_reliability``, ...).
    :return: the transport, subscribed and ready to send.
    :raises ValueError: on an unknown name (the message lists the valid ones) or a bad keyword.
    """
    if isinstance(name, Transport):
        if kwargs:
            raise ValueError("transport keywords apply only when the transport is 'dds' or 'ros2', not a Transport")
        return name
    if name == "dds":
        from honeybadger_gym.real.dds import DDSTransport as backend
    elif name == "ros2":
        from honeybadger_gym.real.ros2 import ROS2Transport as backend
    else:
        raise ValueError(f"unknown transport {name!r}; choose one of {list(TRANSPORTS)} or pass a Transport")
    valid = [p for p in inspect.signature(backend).parameters if p != "self"]
    unknown = sorted(set(kwargs) - set(valid))
    if unknown:
        raise ValueError(f"{backend.__name__} got unknown keyword(s) {unknown}; valid keywords: {valid}")
    return backend(**kwargs)

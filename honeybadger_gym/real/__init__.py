"""The real HoneyBadger over ROS 2: transports, the real-robot env, and what the twin shares with it."""

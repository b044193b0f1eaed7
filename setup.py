"""Install script for sb3-crossq-loco and the honeybadger_gym environments."""

from setuptools import find_packages, setup

with open("README.md", encoding="utf-8") as f:
    long_description = f.read()

#: ROS 2's client library and the standard messages as wheels from the package index (no ROS install needed): the
#: "ros2" transport runs on them, on Fast DDS, ROS 2's default middleware. Tested with ROS 2 Kilted's (rclpy 9.1).
ROS2 = ["ros-rclpy>=9", "ros-sensor-msgs>=5", "ros-std-msgs>=5", "ros-geometry-msgs>=5", "ros-nav-msgs>=5",
        "ros-rmw-fastrtps-cpp>=9"]
#: Exporting a policy to ONNX and running it without torch (``python -m sb3_crossq_loco.export``, ``play``).
ONNX = ["onnx>=1.15", "onnxruntime>=1.17"]
#: Hyperparameter sweeps across machines on a PostgreSQL database (``-optimize --storage postgresql://...``).
SWEEPS = ["psycopg[binary]>=3.1"]
#: The documentation site (``sphinx-build -W -b html docs docs/_build/html``).
DOCS = ["sphinx>=7", "myst-parser>=2", "furo>=2023.9", "sphinx-autodoc-typehints>=1.25", "sphinx-argparse>=0.4"]

setup(
    name="sb3-crossq-loco",
    version="0.1.0",
    description=(
        "CrossQ for Stable-Baselines3 and the HoneyBadger quadruped environments of "
        "'Gait in Eight: Efficient On-Robot Learning for Omnidirectional Quadruped Locomotion'"
    ),
    long_description=long_description,
    long_description_content_type="text/markdown",
    packages=[*find_packages(include=["sb3_crossq_loco", "sb3_crossq_loco.*", "honeybadger_gym", "honeybadger_gym.*"]),
              "sb3_crossq_loco.zoo_configs"],
    # the rl_zoo3 configs live at the top of the repo and install inside the package
    package_dir={"sb3_crossq_loco.zoo_configs": "zoo_configs"},
    package_data={"honeybadger_gym": ["assets/*.xml", "real/msg/*.msg", "real/msg/*.md"],
                  "sb3_crossq_loco.zoo_configs": ["*.yml"]},
    entry_points={"console_scripts": [
        "sb3-crossq-zoo = sb3_crossq_loco.zoo:main",
        "sb3-crossq-onrobot = sb3_crossq_loco.onrobot.cli:main",
        "sb3-crossq-export = sb3_crossq_loco.export:main",
    ]},
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24,<3",
        "gymnasium>=1.0,<2",
        "mujoco>=3.1,<5",
        "pin>=3.0,<5",
        # A range 2.13.0 satisfies: install torch==2.13.0 (CPU build) first so no CUDA build is pulled.
        "torch>=2.3,<2.14",
        "stable-baselines3>=2.4,<3",
        "sb3-contrib>=2.4,<3",
        # progress_bar=True in learn(), and the learning-curve plots of the examples
        "tqdm>=4.60",
        "rich>=12",
        "matplotlib>=3.7",
        # the zoo command line and hyperparameter search
        "rl_zoo3>=2.4,<3",
        "optuna>=3.4",
        "pandas>=1.5",  # rl_zoo3 writes the -optimize report with it
        "pyyaml>=6",
        # the real robot's "dds" transport and the digital twin (ROS 2's wire protocol, no ROS install)
        "cyclonedds>=11,<12",  # tested with 11.0.1
    ],
    extras_require={
        "ros2": ROS2,
        "onnx": ONNX,
        "docs": DOCS,
        "sweeps": SWEEPS,
        # SB3's tensorboard_log= and rl_zoo3's --tensorboard-log need it
        "tensorboard": ["tensorboard>=2.10"],
        # the tests drive the "ros2" transport (rclpy) and a plain rclpy robot, and run exported ONNX policies;
        # pytest-xdist runs the tests that hold no wall-clock loop on two workers
        # and share an -optimize study through a PostgreSQL server of their own
        "tests": ["pytest>=7", "pytest-xdist>=3", "ruff>=0.4", *ROS2, *ONNX, *SWEEPS],
    },
)

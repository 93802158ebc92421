"""navhd_sim: the simulated SparkFun micro:bot (importable without rclpy).

    import gymnasium as gym, navhd_sim
    env = gym.make("navhd_sim/Microbot-v0", profile="nominal")
    vec = navhd_sim.VectorMicrobotEnv(64, profile="nominal", seed=0)

Modules: layout (sensors, normalize), profiles (SimConfig, nominal / field), geometry (sensor
cones, clearance, kinematics), world (batched rules), physics (pymunk), env, vector_env,
demonstrator, render.
"""

from gymnasium.envs.registration import register, registry

from navhd.layout import SensorLayout, SensorSpec, default_layout, normalize, ring_layout

from .env import ACTION_NAMES, FORWARD, FORWARD_LEFT, FORWARD_RIGHT, STOP, MicrobotEnv
from .profiles import PROFILES, SimConfig, get_profile
from .vector_env import VectorMicrobotEnv

__version__ = "0.1.0"

ENV_ID = "navhd_sim/Microbot-v0"
if ENV_ID not in registry:
    # No max_episode_steps: the env truncates itself at config.max_steps (which profiles and
    # overrides change), so a TimeLimit with a fixed count would disagree with it.
    register(id=ENV_ID, entry_point="navhd_sim.env:MicrobotEnv")

__all__ = [
    "ACTION_NAMES", "ENV_ID", "FORWARD", "FORWARD_LEFT", "FORWARD_RIGHT", "PROFILES", "STOP",
    "MicrobotEnv", "SensorLayout", "SensorSpec", "SimConfig", "VectorMicrobotEnv",
    "default_layout", "get_profile", "normalize", "ring_layout",
]  # fmt: skip

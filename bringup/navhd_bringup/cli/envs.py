"""The environments the `navhd` command line trains and evaluates in.

`make_vector_env` builds the simulator's vector env (`navhd_sim.VectorMicrobotEnv`) or, for a
spec "package.module:function", whatever that function returns (a gymnasium vector env); the
tests use that to train on small envs of their own. The learners (`navhd.learn`) take the env
they are given: this is the one place where learning meets the simulator.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol

import numpy as np
from navhd_sim.vector_env import VectorMicrobotEnv

from navhd.demonstrator import ScriptedDemonstrator
from navhd.layout import default_layout, ring_layout

SIM = "navhd_sim"


def sim_layout_from(policy: Any, env: str) -> Any:
    """A policy's (navhd.policy.Policy) sensor layout as the simulator's object (None: the env's
    default). Here, not in cli.evaluate, so that experiments.hil, which cli.evaluate runs, can
    use it without an import cycle."""
    if env != SIM or policy.layout is None:
        return None
    from navhd.layout import SensorLayout

    return SensorLayout.from_dict(policy.layout)


def _resolve(spec: str) -> Any:
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
        return getattr(module, attr) if attr else module
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"env spec {spec!r}: {exc}") from None


def make_vector_env(
    num_envs: int, seed: int, *, env: str = SIM, profile: str = "nominal", layout: Any = None
) -> Any:
    """A gymnasium vector env of `num_envs` copies.

    Args:
        env: "navhd_sim" (the simulator) or "package.module:function"; the function is called as
            function(num_envs=, seed=, profile=, layout=).
        profile: the simulator's profile name (navhd_sim.profiles).
        layout: a navhd_sim SensorLayout, or None for the default.
    """
    if env == SIM:
        return VectorMicrobotEnv(num_envs, profile=profile, layout=layout, seed=seed)
    return _resolve(env)(num_envs=num_envs, seed=seed, profile=profile, layout=layout)


class Demonstrator(Protocol):
    """A scripted expert over a vector of envs: `act_batch(obs [E, d]) -> actions [E]`;
    `reset(rows=mask)` forgets per-env state (a turn in progress) when those envs start anew."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray: ...

    def reset(self, rows: np.ndarray | None = None) -> None: ...


class _SimDemonstrator:
    def __init__(self, layout: Any) -> None:
        self.demo = ScriptedDemonstrator(layout if layout is not None else default_layout())

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return self.demo.act_batch(obs, normalized=True)

    def reset(self, rows: np.ndarray | None = None) -> None:
        self.demo.reset(rows)


def make_demonstrator(env: str = SIM, layout: Any = None) -> Demonstrator:
    """The scripted expert that records imitation data: navhd_sim's ScriptedDemonstrator, or
    the `demonstrator(layout)` function of a "package.module:function" env spec's module."""
    if env == SIM:
        return _SimDemonstrator(layout)
    return _resolve(env.partition(":")[0]).demonstrator(layout)


def sim_layout(sensors: int | None) -> Any:
    """The simulator's layout for `--sensors D` (None: the default 8-sensor layout)."""
    if sensors is None:
        return default_layout()
    return ring_layout(sensors)

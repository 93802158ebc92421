"""The user-play imitation dataset of Fig. 5a, recorded the paper's way, at every sensor count.

The paper (section V-A) drove the robot by hand in its 8.76 ft enclosure while a person first
random-walked (3 minutes), then chased the robot with sporadic pauses (3 minutes); NavHD and the
baselines were trained on that play with an 8:2 split. Here, in the simulator:

- One continuous session of `minutes` of simulated time at the control rate (5 Hz), in the
  `nominal` arena (pymunk motion) with its one chaser. The first half of the steps the chaser is
  held in its random walk, the second half in its chase with sporadic pauses (`Worlds.
  hold_chaser_phase`; the walk, chase and pause rules are the simulator's own). After a
  collision the episode resets at once (a person puts the robot back; the seconds that takes are
  not counted) and the session goes on in the same phase until its steps are spent. Episodes are
  never truncated (max_steps = the session's steps).
- The "user" is the scripted demonstrator (`navhd.demonstrator.ScriptedDemonstrator`) made
  human-like by `UserModel`; there is no person here. It sees the *scene*, not any recorded
  sensor layout: exact distances along `UserModel.view_rays` narrow rays (3 degrees each for
  120) around the robot, so no recorded sensor count is privileged by being the user's own view.
- Every step records the readings of every requested layout (`sim_layout(S)`: a ring of S
  MB1010-like sonars, the layout `navhd train --sensors S` evaluates with) from the same world
  state (`OneWorld.observe_layout`, which draws nothing from the world's generator), with the
  key the user held at that step as the label. The decisions and the trajectory are therefore
  the same in every file; only the sensor count differs.

Files: `<out_dir>/userplay-d<S>-s<seed>.npz`, loadable by `navhd.learn.files.load_imitation`
(arrays `obs` [N, S] float32 and `actions` [N] int64, plus `phase` [N] (0 walk, 1 chase),
`paused` [N], `episode` [N] and `meta`, a JSON string with the settings, their hash and the
session's counts). Written deterministically (fixed zip timestamps): the same seed gives
byte-identical files. `ensure_dataset` reuses a file whose settings hash matches and regenerates
otherwise.

Limit: at most 128 sensors (navhd_msgs/SensorLayout.MAX_SENSORS, also the models' `d` bound).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import zipfile
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from navhd_sim.env import MicrobotEnv
from navhd_sim.geometry import SensorModel
from navhd_sim.profiles import get_profile
from navhd_sim.world import CHASE, WALK

from navhd.demonstrator import ScriptedDemonstrator
from navhd.layout import MAX_SENSORS, MB1010_MAX_RANGE, SensorLayout, ring_layout
from navhd_bringup.cli.envs import sim_layout

FORMAT = "navhd-userplay"
GENERATOR_VERSION = 1
"""Bump when the recording method changes: files of an older version are regenerated."""
PROFILE = "nominal"
_USER_STREAM = 1  # the user's random stream, apart from the world's (seeded by `seed` itself)


@dataclass(frozen=True)
class UserModel:
    """How the simulated user departs from the scripted demonstrator (all draws seeded).

    A person reacts to what they saw a moment ago, sometimes presses a key late, sometimes not at
    all. Each step the user draws the same three numbers, whatever happens.
    """

    view_rays: int = 120
    """Rays of the user's view of the scene (noise-free, fov 2 pi / view_rays each)."""
    slow_prob: float = 0.3
    """Reaction delay: the decision uses the view of 1 frame (200 ms) ago, or of 2 frames
    (400 ms) ago with this probability; about a person's visual reaction time."""
    late_prob: float = 0.1
    """A wanted change of key is pressed `late_frames` frames late."""
    late_frames: tuple[int, int] = (1, 3)
    """Inclusive range of a late press's extra delay, frames."""
    miss_prob: float = 0.05
    """A wanted change of key is missed: the old key stays held until the user wants another."""

    def __post_init__(self) -> None:
        if not isinstance(self.view_rays, int) or not 1 <= self.view_rays <= MAX_SENSORS:
            raise ValueError(f"view_rays must be an int in 1..{MAX_SENSORS}, got "
                             f"{self.view_rays!r}")
        for name in ("slow_prob", "late_prob", "miss_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.late_prob + self.miss_prob > 1.0:
            raise ValueError("late_prob + miss_prob must be at most 1")
        lo, hi = self.late_frames
        if not 1 <= lo <= hi:
            raise ValueError(f"late_frames must be (lo, hi) with 1 <= lo <= hi, got {(lo, hi)}")

    def view_layout(self) -> SensorLayout:
        """The user's eye: narrow rays from the footprint's edge, seeing from 0 m."""
        return ring_layout(self.view_rays, fov=2 * math.pi / self.view_rays, min_range=0.0,
                           max_range=MB1010_MAX_RANGE)


class SimulatedUser:
    """The demonstrator behind a reaction delay and imperfect key presses (`UserModel`).

    `key(view, t)` takes the user's view at step t and returns the key held during step t.
    """

    def __init__(self, model: UserModel, rng: np.random.Generator) -> None:
        self.model, self.rng = model, rng
        self.demo = ScriptedDemonstrator(model.view_layout())
        self.reset()

    def reset(self) -> None:
        """A new episode: the robot was put back, nothing seen yet, no key held."""
        self.demo.reset()
        self.views: deque[np.ndarray] = deque(maxlen=3)
        self.held: int | None = None
        self.wanted: int | None = None
        self.press_at: int | None = None

    def key(self, view: np.ndarray, t: int) -> int:
        m = self.model
        u_lag, u_press, u_late = self.rng.random(3)
        self.views.append(view)
        lag = 2 if u_lag < m.slow_prob else 1
        seen = self.views[max(0, len(self.views) - 1 - lag)]  # the first frame at a start
        want = self.demo.act(seen, normalized=True)
        if self.held is None:  # the first key of an episode is pressed as soon as it is wanted
            self.held = self.wanted = want
            return want
        if want != self.wanted:
            self.wanted = want
            if u_press < m.miss_prob:
                self.press_at = None
            elif u_press < m.miss_prob + m.late_prob:
                lo, hi = m.late_frames
                self.press_at = t + lo + math.floor(u_late * (hi - lo + 1))
            else:
                self.press_at = t
        if self.press_at is not None and t >= self.press_at:
            self.held, self.press_at = self.wanted, None
        return self.held


def dataset_path(out_dir: Path, sensors: int, seed: int) -> Path:
    return Path(out_dir) / f"userplay-d{sensors}-s{seed}.npz"


def session_settings(seed: int, minutes: float, user: UserModel) -> dict[str, Any]:
    """Everything the session's trajectory depends on (not the recorded layouts)."""
    cfg = _profile(minutes)
    sim = {k: v for k, v in dataclasses.asdict(cfg).items() if k != "extras"}
    return {"format": FORMAT, "generator_version": GENERATOR_VERSION, "seed": seed,
            "minutes": minutes, "steps": _steps(minutes), "sim": sim,
            "user": dataclasses.asdict(user), "user_view": user.view_layout().to_dict()}


def settings_hash(settings: dict[str, Any], layout: SensorLayout) -> str:
    text = json.dumps({"session": settings, "layout": layout.to_dict()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def ensure_dataset(
    out_dir: Path, sensors: list[int], seed: int, minutes: float = 6.0,
    user: UserModel | None = None,
) -> dict[int, Path]:
    """One user-play dataset file per sensor count, all from one recorded session.

    Files already there whose settings hash matches are reused; the others are (re)written from
    one new recording of the session (the same session: it does not depend on which sensor
    counts are recorded). Writes are atomic, so runs racing on the same file are harmless.

    Args:
        out_dir: where the files go (made if missing).
        sensors: sensor counts, each 1..128 (ring layouts, `sim_layout(S)`).
        seed: seeds the world and the user.
        minutes: simulated session time; the first half walk, the second chase.
        user: the simulated user's imperfections (default `UserModel()`).

    Returns {sensor count: path}.
    """
    counts = _check_args(sensors, seed, minutes)
    user = user or UserModel()
    settings = session_settings(seed, minutes, user)
    layouts = {s: sim_layout(s) for s in counts}
    hashes = {s: settings_hash(settings, layouts[s]) for s in counts}
    paths = {s: dataset_path(out_dir, s, seed) for s in counts}
    stale = [s for s in counts if not _is_valid(paths[s], hashes[s], s, settings["steps"])]
    if stale:
        session = record_session(seed, minutes, {s: layouts[s] for s in stale}, user)
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        for s in stale:
            meta = {"settings_hash": hashes[s], "sensors": s, "layout": layouts[s].to_dict(),
                    "settings": settings, "stats": session["stats"]}
            arrays = {"obs": session["obs"][s], "actions": session["actions"],
                      "phase": session["phase"], "paused": session["paused"],
                      "episode": session["episode"],
                      "meta": np.array(json.dumps(meta, sort_keys=True))}
            _write_npz(paths[s], arrays)
    return paths


def record_session(
    seed: int, minutes: float, layouts: dict[int, SensorLayout], user: UserModel | None = None
) -> dict[str, Any]:
    """Run the session and read every layout at every step (see the module docstring).

    Returns obs {S: [N, S] float32}, actions [N] int64, phase [N] int8 (the chaser's mode in
    each step, as the world ran it), paused [N] bool (the chaser stood still), episode [N] int32,
    and stats (steps, episodes, collisions per phase, paused steps, action counts per phase).
    """
    _check_args(list(layouts), seed, minutes)
    user = user or UserModel()
    cfg = _profile(minutes)
    total, walk_steps = _steps(minutes), _steps(minutes) // 2
    env = MicrobotEnv(cfg, layout=user.view_layout())
    world = env.worlds
    models = {s: SensorModel(lay, world.arena if cfg.walls else None)
              for s, lay in layouts.items()}
    person = SimulatedUser(user, np.random.default_rng([seed, _USER_STREAM]))
    obs = {s: np.empty((total, s), dtype=np.float32) for s in layouts}
    actions = np.empty(total, dtype=np.int64)
    phase = np.empty(total, dtype=np.int8)
    episode = np.empty(total, dtype=np.int32)
    paused = np.empty(total, dtype=bool)
    view, _ = env.reset(seed=seed)
    episodes, collisions = 0, 0

    def hold_phase(t: int) -> None:
        if t < walk_steps:
            world.hold_chaser_phase([0], WALK, walk_steps - t)
        else:
            world.hold_chaser_phase([0], CHASE, total - t)

    hold_phase(0)
    for t in range(total):
        if t == walk_steps:
            hold_phase(t)
        for s, model in models.items():
            obs[s][t] = world.observe_layout(model)
        key = person.key(view, t)
        actions[t], episode[t] = key, episodes
        view, _, terminated, truncated, info = env.step(key)
        # What the chaser did in this step (the phase held, and whether it stood paused).
        phase[t], paused[t] = world.chaser_mode[0, 0], world.chaser_pause[0, 0] > 0
        if terminated or truncated:
            collisions += int(info["collision"] or info["out_of_bounds"])
            episodes += 1
            view, _ = env.reset()
            person.reset()
            hold_phase(t + 1)
    env.close()
    counts = {name: np.bincount(actions[phase == p], minlength=4).tolist()
              for p, name in ((0, "walk"), (1, "chase"))}
    ends = np.flatnonzero(np.diff(episode)) if total > 1 else np.array([], dtype=np.int64)
    stats = {"steps": total, "episodes": episodes + 1, "collisions": collisions,
             "collisions_walk": int((phase[ends] == WALK).sum()),
             "collisions_chase": int((phase[ends] == CHASE).sum()),
             "paused_steps": int(paused.sum()), "action_counts": counts}
    return {"obs": obs, "actions": actions, "phase": phase, "paused": paused, "episode": episode,
            "stats": stats}


def _profile(minutes: float):
    return get_profile(PROFILE, max_steps=max(_steps(minutes), 1))


def _steps(minutes: float) -> int:
    return int(round(minutes * 60.0 * get_profile(PROFILE).control_rate))


def _check_args(sensors: list[int], seed: int, minutes: float) -> list[int]:
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if not isinstance(minutes, int | float) or not math.isfinite(minutes) or minutes <= 0:
        raise ValueError(f"minutes must be a finite number > 0, got {minutes!r}")
    if _steps(minutes) < 10:
        raise ValueError(f"{minutes} minutes is under 10 steps: too short to split 8:2")
    if not sensors:
        raise ValueError("give at least one sensor count")
    for s in sensors:
        if not isinstance(s, int) or isinstance(s, bool) or not 1 <= s <= MAX_SENSORS:
            raise ValueError(
                f"sensor count {s!r}: must be an int in 1..{MAX_SENSORS} (the most a layout "
                "holds: navhd_msgs/SensorLayout.MAX_SENSORS, also the models' d bound)"
            )
    return sorted(set(sensors))


def _is_valid(path: Path, expected_hash: str, sensors: int, steps: int) -> bool:
    """The file loads, was made with these settings, and has the shapes they imply."""
    if not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"].item()))
            shapes = {k: z[k].shape for k in ("obs", "actions", "phase", "paused", "episode")}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return False
    return (meta.get("settings_hash") == expected_hash and shapes["obs"] == (steps, sensors)
            and all(shapes[k] == (steps,) for k in ("actions", "phase", "paused", "episode")))


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez without its wall-clock zip timestamps (byte-identical reruns), atomically."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asarray(arr), allow_pickle=False)
    os.replace(tmp, path)

"""Hardware in the loop: simulated episodes in which every action comes from the quantized
firmware running under QEMU.

    checkpoint --navhd export--> blob --ModelChunks (BridgeLink.upload_model)--> firmware (QEMU)
    simulator --RangeArray frame--> firmware --Action frame--> simulator steps with it

One `FirmwareLoop` boots the mps2-an386 app image once and takes any number of checkpoints (each
exported with its own model version and uploaded over the serial link the way bridge_node does).
`run()` plays the episodes of `navhd eval` (the same vector env and seeds, so firmware and float
episodes pair up by index) in lockstep: every sensor frame of every env goes to the firmware as a
wire RangeArray stamped with a frame number, and the Action that answers must carry that stamp
and the uploaded model's version; no answer in time, a dead QEMU or a lost link raises
FirmwareLoopError (there is no fallback to the float policy). On the way it records, per frame,
the float policy's action on the same observation (agreement), the Python integer reference's
(navhd.export.fixed_point: the firmware must match it bit for bit) and the round-trip time.

    with FirmwareLoop() as hil:
        result = hil.run(Path("models/navhd_dqn/model.pt"), "field", episodes=10, seed=123)
    result.episodes, result.agreement, result.latency_p50_ms

`firmware_episodes()` is the one-call form; `float_episodes()` the float policy's side of the pair.
"""

from __future__ import annotations

import queue
import tempfile
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from navhd.bridge import BridgeLink, LinkConfig, LinkDown, LinkEvents, check_blob
from navhd.checkpoint import Checkpoint, load_checkpoint
from navhd.export.exporter import ExportReport
from navhd.learn.envs import EpisodeStats
from navhd.policy import Policy
from navhd.wire import Action, RangeArray, Stamp
from navhd_bringup.qemu import ICOUNT, Qemu, qemu_image

FIRMWARE_MODEL = "navhd"
"""The one model the app firmware runs (DNN and ReactHD exist only as bench images)."""


class FirmwareLoopError(RuntimeError):
    """The firmware in the loop failed: no answer in time, a wrong answer, QEMU or the link died.
    The FirmwareLoop that raised it is closed."""


class UnsupportedModel(ValueError):
    """The checkpoint holds a model the app firmware cannot run."""


@dataclass
class HilResult:
    """One checkpoint's firmware-in-the-loop episodes and what was measured along the way."""

    checkpoint: str
    profile: str
    seed: int
    model_version: int
    """The version the blob was exported and uploaded with (every Action carried it)."""
    episodes: list[EpisodeStats]
    frames: int
    """RangeArray frames the firmware answered (every env's frame of every vector step)."""
    agreement: float
    """Share of frames where the firmware's action is the float policy's on the same frame."""
    reference_mismatches: int
    """Frames where the firmware's action differs from the Python integer reference's (0)."""
    failsafe_stops: int
    """Frames the firmware answered with a fail-safe STOP (malformed or too many unknowns)."""
    latency_p50_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    """Round trip per frame: RangeArray written -> its Action decoded by the link."""
    run_s: float
    """Wall time of the episodes (export and upload not included)."""
    upload_s: float
    export: ExportReport
    float_actions: np.ndarray = field(repr=False)
    firmware_actions: np.ndarray = field(repr=False)
    frame_episodes: np.ndarray = field(repr=False)
    """[frames]: the episode (index into `episodes`) each frame belongs to."""
    ranges: np.ndarray = field(repr=False)
    """[frames, d]: the ranges (m) of each frame sent, as the firmware read them."""

    @property
    def episode_agreement(self) -> list[float]:
        """Per episode, the share of its frames where firmware and float policy agree."""
        same = self.firmware_actions == self.float_actions
        return [float(same[self.frame_episodes == i].mean()) if (self.frame_episodes == i).any()
                else 1.0 for i in range(len(self.episodes))]

    @property
    def episodes_per_s(self) -> float:
        return len(self.episodes) / self.run_s

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.run_s

    def summary(self) -> dict[str, Any]:
        """The figures as one flat JSON-able dict (distances per episode included)."""
        return {
            "checkpoint": self.checkpoint, "profile": self.profile, "seed": self.seed,
            "model_version": self.model_version, "episodes": len(self.episodes),
            "distance_mean": float(np.mean([s.distance for s in self.episodes])),
            "distances": [round(s.distance, 3) for s in self.episodes],
            "collisions": int(sum(s.collision for s in self.episodes)),
            "frames": self.frames, "agreement": self.agreement,
            "episode_agreement": [round(a, 4) for a in self.episode_agreement],
            "reference_mismatches": self.reference_mismatches,
            "failsafe_stops": self.failsafe_stops,
            "export_agreement": self.export.agreement,
            "latency_p50_ms": self.latency_p50_ms, "latency_p99_ms": self.latency_p99_ms,
            "latency_max_ms": self.latency_max_ms, "run_s": self.run_s,
            "upload_s": self.upload_s, "episodes_per_s": self.episodes_per_s,
            "frames_per_s": self.frames_per_s,
        }


class _FrameTap:
    """A vector env passed through, keeping the REP 117 ranges (info["ranges_m"], metres) of
    the observations it last returned: the frames the firmware is sent."""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.num_envs = env.num_envs
        self.metadata = env.metadata
        self.ranges: np.ndarray | None = None
        self.over = np.zeros(env.num_envs, dtype=bool)
        """Envs whose first episode has ended (the one each reports, one env per episode)."""

    def _keep(self, info: dict) -> None:
        if "ranges_m" not in info:
            raise ValueError("the env reports no info['ranges_m']: the firmware needs raw ranges")
        self.ranges = np.asarray(info["ranges_m"], dtype=np.float32)

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        self._keep(info)
        self.over[:] = False
        return obs, info

    def step(self, actions: np.ndarray) -> tuple[Any, Any, Any, Any, dict]:
        out = self.env.step(actions)
        self._keep(out[4])
        self.over |= np.asarray(out[2], dtype=bool) | np.asarray(out[3], dtype=bool)
        return out


def _eval_env(policy: Policy, profile: str, episodes: int, seed: int) -> Any:
    """The vector env `navhd eval` evaluates this policy in (one env per episode)."""
    from navhd_bringup.cli.envs import SIM, make_vector_env, sim_layout_from

    env = make_vector_env(episodes, seed, profile=profile, layout=sim_layout_from(policy, SIM))
    width = env.single_observation_space.shape[0]
    if width != policy.num_sensors:
        env.close()
        raise ValueError(f"the model reads {policy.num_sensors} sensors, the env has {width}")
    return env


def float_episodes(checkpoint: Path, profile: str, episodes: int,
                   seed: int) -> list[EpisodeStats]:
    """The float policy's episodes `firmware_episodes` pairs with: `navhd eval`'s, index by
    index (same env, same seed)."""
    from navhd.learn.evaluate import run_episodes

    _check_args(episodes)
    policy = Policy.from_checkpoint(checkpoint)
    env = _eval_env(policy, profile, episodes, seed)
    try:
        return run_episodes(lambda obs: policy.act(obs)[0], env, episodes, seed,
                            history=policy.history)
    finally:
        env.close()


def _check_args(episodes: int) -> None:
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")


def _percentiles_ms(latencies_s: list[float]) -> tuple[float, float, float]:
    a = np.asarray(latencies_s, dtype=np.float64) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())


class FirmwareLoop:
    """The app firmware booted once under QEMU, its UART held by a BridgeLink.

    Args:
        image: the mps2-an386 ELF (default: built from this checkout, navhd_bringup.qemu).
        answer_timeout: s to wait for the Action answering one frame.
        boot_timeout: s for QEMU to boot and the link handshake to complete.
        export_observations: simulator frames `navhd export` calibrates and checks on (its
            default 4000); fewer exports faster and quantizes a little differently.
        early_exit: `navhd export --early-exit` for the blob sent: "none" (format 2, the full
            path), "exact" or "stat" (format 3: the firmware stops at the exporter's checkpoint).
        baud: the link's line rate; chunks of an upload are paced at it (the robot's 115200).
        qemu_args: more qemu-system-arm options; ICOUNT by default (the round trip is ~2x
            shorter, see navhd_bringup.qemu.ICOUNT), () for QEMU's defaults.

    A context manager (boots on entry, powers off on exit). After a FirmwareLoopError it is
    closed: later runs raise at once.
    """

    def __init__(self, image: Path | None = None, *, answer_timeout: float = 2.0,
                 boot_timeout: float = 20.0, export_observations: int = 4000,
                 baud: int = 115200, qemu_args: tuple[str, ...] = ICOUNT,
                 early_exit: str = "none") -> None:
        if answer_timeout <= 0 or boot_timeout <= 0:
            raise ValueError("answer_timeout and boot_timeout must be positive")
        if early_exit not in ("none", "exact", "stat"):
            raise ValueError(f"early_exit must be none, exact or stat, not {early_exit!r}")
        self.early_exit = early_exit
        self.image = image
        self.answer_timeout = answer_timeout
        self.boot_timeout = boot_timeout
        self.export_observations = export_observations
        self.baud = baud
        self.qemu_args = qemu_args
        self.qemu: Qemu | None = None
        self.link: BridgeLink | None = None
        self._answers: queue.Queue[Action | LinkDown] = queue.Queue()
        self._frame_no = 0
        self._version = 0  # the highest model version the firmware ran or was given
        self._exports: dict[str, tuple[int, bytes, ExportReport]] = {}  # by checkpoint sha256
        self._dead: str | None = None
        self._workdir = tempfile.TemporaryDirectory(prefix="navhd-hil-")

    # --- lifecycle --------------------------------------------------------------------------
    def start(self) -> FirmwareLoop:
        image = self.image if self.image is not None else qemu_image()
        self.qemu = Qemu(image, extra_args=self.qemu_args).start()
        events = LinkEvents(on_action=self._answers.put, on_down=self._answers.put)
        # silence_timeout: the firmware's 1 Hz Telemetry keeps the link up between runs.
        self.link = BridgeLink(LinkConfig(port=self.qemu.url, baud=self.baud,
                                          handshake_timeout=self.boot_timeout,
                                          silence_timeout=5.0), events)
        self.link.start()
        if not self.link.wait_up(self.boot_timeout):
            self._fail(f"the firmware did not complete the handshake within "
                       f"{self.boot_timeout} s ({self.link.last_down})")
        while not self._answers.empty():  # refused connects while QEMU opened its socket
            self._answers.get_nowait()
        fw = self.link.firmware
        self._version = max(self._version, fw.model_version if fw is not None else 0)
        return self

    def close(self) -> None:
        if self.link is not None:
            self.link.close()
        if self.qemu is not None:
            self.qemu.stop()
        self._workdir.cleanup()

    def __enter__(self) -> FirmwareLoop:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _fail(self, what: str, link_lost: bool = False) -> NoReturn:
        """Close the loop and raise FirmwareLoopError saying what happened and how QEMU is.

        `link_lost`: the socket closed, so QEMU is probably ending: give it a moment to be
        reaped, so the message can say how it ended."""
        qemu = self.qemu
        status = "QEMU was not started"
        if qemu is not None:
            code = qemu.exit_code(wait=2.0 if link_lost else 0.0)
            if code is None:
                status = "QEMU still runs"
                qemu.stop()
            else:
                err = qemu.stop().strip()
                status = f"QEMU exited with status {code}" + (f": {err}" if err else "")
        self._dead = f"{what} ({status})"
        if self.link is not None:
            self.link.close()
        raise FirmwareLoopError(self._dead)

    # --- one checkpoint ---------------------------------------------------------------------
    def load(self, checkpoint: Path) -> tuple[Policy, int, bytes, ExportReport, float]:
        """Export a NavHD checkpoint (once per checkpoint content) and put it on the firmware.

        Each export gets a model version of its own, above any the firmware ran, so the Hello
        that ends an upload can only confirm this model (it is not the checkpoint's version).
        Returns (the float policy, the model version, the blob, the export report, the upload's
        seconds: 0 when the firmware runs it already).
        """
        from navhd_sim.rollouts import simulated_ranges

        from navhd.export.exporter import export_checkpoint

        ckpt = firmware_checkpoint(checkpoint)
        self._check_alive()
        assert self.link is not None
        if ckpt.checksum not in self._exports:
            version = self._version + 1
            out = Path(self._workdir.name) / f"v{version}"
            report = export_checkpoint(checkpoint, out, version=version,
                                       frames=simulated_ranges,
                                       observations=self.export_observations,
                                       early_exit=self.early_exit)
            self._version = version
            self._exports[ckpt.checksum] = (version, Path(report.blob).read_bytes(), report)
        version, blob, report = self._exports[ckpt.checksum]
        fw = self.link.firmware
        upload_s = 0.0
        if fw is None or fw.model_version != version:
            checked = check_blob(version, blob, zlib.crc32(blob),
                                 fw.num_sensors if fw is not None and fw.num_sensors else None)
            result = self.link.upload_model(checked.version, checked.blob)
            if not result.ok:
                self._fail(f"the firmware did not take model v{version}: {result.detail}")
            upload_s = result.seconds
        return Policy.from_checkpoint(ckpt), version, blob, report, upload_s

    def run(self, checkpoint: Path, profile: str, episodes: int, seed: int) -> HilResult:
        """`episodes` test episodes of `checkpoint` in `profile`, acted by the firmware.

        Args:
            checkpoint: a `navhd` checkpoint (DIR/model.pt).
            profile: the simulator profile (nominal, field, ...).
            episodes: one env each, as `navhd eval --episodes`.
            seed: the evaluation seed (`navhd eval --seed`): the env seeds, so episode i pairs
                with episode i of `float_episodes(checkpoint, profile, episodes, seed)`.
        Raises:
            UnsupportedModel: not a NavHD checkpoint.
            FirmwareLoopError: the firmware did not answer, answered wrongly, or died.
        """
        from navhd.learn.evaluate import run_episodes

        _check_args(episodes)
        policy, version, blob, report, upload_s = self.load(checkpoint)
        env = _eval_env(policy, profile, episodes, seed)
        tap = _FrameTap(env)
        max_range = np.asarray(env.layout.as_arrays()["max_range"], dtype=np.float64)
        layout_version = int(env.layout.version)
        frames: list[np.ndarray] = []
        fw_actions: list[int] = []
        frame_envs: list[np.ndarray] = []
        float_actions: list[np.ndarray] = []
        latencies: list[float] = []
        stops = 0

        def act(obs: np.ndarray) -> np.ndarray:
            nonlocal stops
            ranges = tap.ranges
            assert ranges is not None
            seen = np.clip(ranges / max_range, 0.0, 1.0)
            if ranges.shape != obs.shape or not np.allclose(seen, obs, atol=1e-4):
                raise RuntimeError("the frames sent and the observations differ")  # a bug here
            # An env whose one reported episode is over idles with STOP until the others end
            # (`run_episodes` keeps stepping every env): its frames go to nobody.
            out = np.full(len(ranges), Action.STOP, dtype=np.int64)
            live = np.flatnonzero(~tap.over)
            for i in live:
                answer, seconds = self._ask(ranges[i], layout_version, version)
                out[i] = answer.action
                stops += answer.reason != Action.REASON_GREEDY
                latencies.append(seconds)
            if live.size:
                frames.append(ranges[live])
                frame_envs.append(live)
                fw_actions.extend(out[live].tolist())
                float_actions.append(np.asarray(policy.act(obs[live])[0], dtype=np.int64))
            return out

        self._drain()
        t0 = time.perf_counter()
        try:
            stats = run_episodes(act, tap, episodes, seed, history=policy.history)
        finally:
            env.close()
        run_s = time.perf_counter() - t0
        fw = np.asarray(fw_actions, dtype=np.int64)
        flt = np.concatenate(float_actions)
        sent = np.concatenate(frames)
        p50, p99, worst = _percentiles_ms(latencies)
        return HilResult(
            checkpoint=str(checkpoint), profile=profile, seed=seed, model_version=version,
            episodes=stats, frames=int(fw.size), agreement=float(np.mean(fw == flt)),
            reference_mismatches=int(np.sum(fw != _reference_actions(blob, sent))),
            failsafe_stops=stops, latency_p50_ms=p50, latency_p99_ms=p99, latency_max_ms=worst,
            run_s=run_s, upload_s=upload_s, export=report, float_actions=flt,
            firmware_actions=fw, frame_episodes=np.concatenate(frame_envs), ranges=sent,
        )

    # --- one frame --------------------------------------------------------------------------
    def _check_alive(self) -> None:
        if self._dead is not None:
            raise FirmwareLoopError(f"this firmware loop is closed: {self._dead}")
        if self.link is None or self.qemu is None:
            raise FirmwareLoopError("the firmware loop is not started (use it as a context)")
        if not self.qemu.alive():
            self._fail("QEMU is gone")

    def _drain(self) -> None:
        """Forget answers nobody waits for (a link loss since the last run still counts)."""
        while True:
            try:
                item = self._answers.get_nowait()
            except queue.Empty:
                return
            if isinstance(item, LinkDown):
                self._fail(f"the firmware link went down: {item}", link_lost=True)

    def _ask(self, ranges: np.ndarray, layout_version: int,
             version: int) -> tuple[Action, float]:
        """Send one frame and wait for its answer: (the Action, the round trip in s)."""
        assert self.link is not None
        self._frame_no += 1
        stamp = Stamp(sec=self._frame_no, nanosec=0)
        frame = RangeArray(header=stamp, layout_version=layout_version,
                           ranges=[float(r) for r in ranges])
        t0 = time.perf_counter()
        if not self.link.send(frame):
            self._fail(f"the firmware link is {self.link.state.value} ({self.link.last_down})",
                       link_lost=True)
        try:
            answer = self._answers.get(timeout=self.answer_timeout)
        except queue.Empty:
            self._check_alive()
            self._fail(f"no Action for frame {self._frame_no} within {self.answer_timeout} s")
        seconds = time.perf_counter() - t0
        if isinstance(answer, LinkDown):
            self._fail(f"the firmware link went down at frame {self._frame_no}: {answer}",
                       link_lost=True)
        got = (answer.header.sec, answer.header.nanosec)
        if got != (stamp.sec, stamp.nanosec):
            self._fail(f"waiting for the answer to frame {stamp.sec}, got one stamped {got}")
        if answer.model_version != version or answer.source != Action.SOURCE_FIRMWARE:
            self._fail(f"frame {stamp.sec} answered by model v{answer.model_version} "
                       f"(source {answer.source}), not the firmware's v{version}")
        return answer, seconds


def _reference_actions(blob: bytes, frames: np.ndarray) -> np.ndarray:
    """The actions the Python integer reference takes on frames [N, d] (the firmware's rules:
    navhd.export.fixed_point.decide, batched where no reading is NaN)."""
    from navhd.export.fixed_point import decide, from_blob, infer_early, observe_q15

    model = from_blob(blob)
    out = np.empty(len(frames), dtype=np.int64)
    clean = ~np.isnan(frames).any(axis=1)
    if clean.any():  # infer_early: a format-3 blob stops where the firmware stops
        out[clean] = infer_early(model, observe_q15(frames[clean], model))[1]
    for i in np.flatnonzero(~clean):
        out[i] = decide(model, frames[i].tolist())[0]
    return out


def firmware_checkpoint(checkpoint: Path) -> Checkpoint:
    """Load a checkpoint the app firmware can run; UnsupportedModel (a ValueError) otherwise."""
    ckpt = load_checkpoint(checkpoint)
    if ckpt.model_name != FIRMWARE_MODEL:
        raise UnsupportedModel(
            f"{checkpoint}: a {ckpt.model_name!r} model; the app firmware runs only "
            f"{FIRMWARE_MODEL!r} models (DNN and ReactHD exist only as bench images)")
    return ckpt


def firmware_episodes(checkpoint: Path, profile: str, episodes: int,
                      seed: int) -> list[EpisodeStats]:
    """`episodes` test episodes of a NavHD checkpoint with the quantized firmware in the loop
    (one QEMU boot): see `FirmwareLoop.run`, whose HilResult also holds the agreement with the
    float policy and the per-frame latency."""
    _check_args(episodes)
    firmware_checkpoint(checkpoint)  # refuse before booting anything
    with FirmwareLoop() as hil:
        return hil.run(Path(checkpoint), profile, episodes, seed).episodes


def main(argv: list[str] | None = None) -> int:
    """`python -m navhd_bringup.experiments.hil --model M --episodes N --seed S --profile P...`:
    one QEMU boot, then per profile one JSON line of the firmware's figures beside the paired
    float episodes' (distance_float_mean, distances_float, collisions_float)."""
    import argparse
    import json

    import torch

    parser = argparse.ArgumentParser(prog="python -m navhd_bringup.experiments.hil")
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="append", default=None,
                        help="simulator profile (repeatable; default nominal and field)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # as `navhd eval`: the float side is timed alike
    with FirmwareLoop() as hil:
        for profile in args.profile or ["nominal", "field"]:
            result = hil.run(args.model, profile, args.episodes, args.seed)
            t0 = time.perf_counter()
            paired = float_episodes(args.model, profile, args.episodes, args.seed)
            line = result.summary()
            line.update({
                "distance_float_mean": float(np.mean([s.distance for s in paired])),
                "distances_float": [round(s.distance, 3) for s in paired],
                "collisions_float": int(sum(s.collision for s in paired)),
                "float_run_s": time.perf_counter() - t0,
            })
            print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

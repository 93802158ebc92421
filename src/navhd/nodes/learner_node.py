"""learner_node: Double DQN on the sim's (or robot's) Transitions, publishing ModelUpdates.

Subscribes:
  transition (navhd_msgs/Transition, reliable, deep)   live experience (actor-learner style)
Publishes:
  model_update (navhd_msgs/ModelUpdate, latched)       FORMAT_CHECKPOINT, every `publish_every`
                                                        updates; the policy node hot-swaps it
The learning runs in a worker thread, so the node is in the graph and answers (subscriptions,
parameter services) from the start. The worker first replays the Transitions of the rosbag2
files in `bags` (MCAP or SQLite3), then learns from the live ones; with `algo: imitation` it
instead fits the (range, action) pairs of those bags (`navhd.learn.offline.fit_imitation`, at
most `max_epochs` with early stopping after `patience`, a progress line every 10 epochs),
publishes the one model and keeps it latched. Checkpoints go to `out/model.pt` atomically; a
restarted DQN learner resumes from there (same weights, replay, optimizer and version counter).
"""

from __future__ import annotations

import threading
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from rclpy.node import Node

from navhd.layout import default_layout, ring_layout
from navhd.learn.dqn import DQNConfig
from navhd.learn.online import OnlineConfig, OnlineLearner, transitions_from_messages
from navhd.ros import interface as ri
from navhd.ros.params import Param, ParameterError, declare
from navhd.security.signing import Signer
from navhd_msgs.msg import ModelUpdate, Transition

if TYPE_CHECKING:
    from navhd.learn.imitation import ImitationConfig

PARAMS = (
    Param("algo", "dqn", "'dqn' (live topic and/or bags) or 'imitation' (bags of range+action)",
          choices=("dqn", "imitation")),
    Param("model", "", "checkpoint to start from; '' = a fresh model"),
    Param("model_name", "navhd", "registry model for a fresh start"),
    Param("sensors", 8, "sensors of a fresh model (8 = the default layout)", low=1),
    Param("out", "runs/online", "folder of the checkpoint; resumes from out/model.pt",
          required=True),
    Param("publish_every", 200, "gradient updates between ModelUpdates", low=1),
    Param("learning_starts", 256, "transitions in the replay before the first update", low=0),
    Param("updates_per_transition", 1.0, "replay ratio", low=0.0),
    Param("max_updates_per_tick", 50, "gradient updates per learning step, at most", low=1),
    Param("tick", 0.05, "s between learning steps", low=0.0, low_exclusive=True),
    Param("bags", (), "rosbag2 files to learn from first"),
    Param("max_epochs", 200, "imitation: epochs at most (early stopping ends most fits sooner)",
          low=1),
    Param("patience", 10, "imitation: epochs without a lower validation loss before it stops",
          low=1),
    Param("seed", 0, "seeds replay sampling and a fresh model", low=0),
    Param("signing_key", "", "Ed25519 private key (navhd keys generate) that signs every "
          "ModelUpdate; '' = unsigned (policy nodes with trusted_keys refuse them)"),
)
JOIN_TIMEOUT = 10.0  # s to let the worker finish its step (a checkpoint write) at shutdown
PROGRESS_EVERY = 10  # imitation epochs between progress lines


class _Stopped(Exception):
    """The node is shutting down: ends a fit between epochs."""


class LearnerNode(Node):
    def __init__(self) -> None:
        super().__init__("learner_node")
        p = declare(self, PARAMS)
        self.signer = Signer.from_file(p["signing_key"]) if p["signing_key"] else None
        if self.signer is None:
            self.get_logger().warning("no signing_key: ModelUpdates go out unsigned, and a policy "
                                      "node with trusted_keys will refuse them")
        # "none" was how a list of no bags used to be written: still means nothing.
        self.bags = [b for b in p["bags"] if b and b != "none"]
        self.update_pub = self.create_publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        self.failure: Exception | None = None
        self._stop = threading.Event()
        if p["algo"] == "imitation":
            job = self._imitation_job(p)
        else:
            job = self._dqn_job(p)
        self.worker = threading.Thread(
            target=self._work, args=(job,), name="learner", daemon=True
        )
        self.worker.start()
        self.create_timer(0.2, self.on_watch)

    # --- setup (executor thread) ------------------------------------------------------------
    def _dqn_job(self, p: dict) -> Callable[[], None]:
        layout = default_layout() if p["sensors"] == 8 else ring_layout(p["sensors"])
        self.learner = OnlineLearner(
            p["out"],
            initial=p["model"] or None,
            model_name=p["model_name"],
            hyper={"d": len(layout)},
            layout=layout,
            dqn=DQNConfig(learning_starts=p["learning_starts"]),
            online=OnlineConfig(
                p["publish_every"], p["learning_starts"], p["updates_per_transition"]
            ),
            seed=p["seed"],
        )
        what = (
            f"resumed {self.learner.path} at v{self.learner.version}"
            if self.learner.resumed
            else f"started {self.learner.model_name} v{self.learner.version}"
        )
        self.get_logger().info(f"{what}, {len(self.learner.trainer.replay)} transitions in replay")
        self.tick, self.max_updates = p["tick"], p["max_updates_per_tick"]
        self.pending: list[Transition] = []
        self._pending_lock = threading.Lock()
        self.create_subscription(Transition, ri.TRANSITION, self.on_transition, ri.TRANSITION_QOS)
        return self._learn_dqn

    def _imitation_job(self, p: dict) -> Callable[[], None]:
        import torch

        if not self.bags:
            raise ParameterError(
                f"{self.get_name()}: algo imitation needs bags of range + action topics"
            )
        if (Path(p["out"]) / "model.pt").exists():
            raise FileExistsError(
                f"{p['out']} already holds a run (model.pt): give another out folder"
            )
        from navhd.learn.imitation import ImitationConfig

        torch.set_num_threads(1)  # small models: threads cost more than they give
        config = ImitationConfig(max_epochs=p["max_epochs"], patience=p["patience"])
        return lambda: self._imitate(p["model_name"], p["out"], p["seed"], config)

    # --- the worker thread ------------------------------------------------------------------
    def _work(self, job: Callable[[], None]) -> None:
        try:
            job()
        except _Stopped:
            pass
        except Exception as exc:  # noqa: BLE001 (re-raised on the executor by on_watch)
            self.get_logger().error(f"learning failed: {exc!r}")
            self.failure = exc

    def _learn_dqn(self) -> None:
        if self.bags:
            from navhd.bags import read_transitions

            batch = read_transitions(self.bags)
            self.get_logger().info(
                f"replaying {self.learner.add(batch)} transitions from {self.bags}"
            )
        while not self._stop.wait(self.tick):
            self._step()

    def _step(self) -> None:
        with self._pending_lock:
            msgs, self.pending = self.pending, []
        if msgs:
            batch, wrong_width = transitions_from_messages(msgs, self.learner.num_sensors)
            if wrong_width:
                self.get_logger().warning(
                    f"dropped {wrong_width} transition(s) whose state is not "
                    f"{self.learner.num_sensors} wide",
                    throttle_duration_sec=10.0,
                )
            self.learner.add(batch)
        if self.learner.step(self.max_updates):
            version, data = self.learner.new_version()
            self.publish_model(version, data)

    def _imitate(self, model_name: str, out: str, seed: int, config: ImitationConfig) -> None:
        """Fit the bags' (range, action) pairs as `navhd train --algo imitation --data` does."""
        from navhd.learn.offline import fit_imitation

        self.get_logger().info(f"fitting {model_name} to the range + action pairs in {self.bags}")
        last: dict[str, float] = {}

        def on_epoch(row: dict[str, float]) -> None:
            if self._stop.is_set():
                raise _Stopped
            last.update(row)
            if int(row["epoch"]) % PROGRESS_EVERY == 0:
                self.get_logger().info(
                    f"fit epoch {int(row['epoch'])}/{config.max_epochs}: validation accuracy "
                    f"{row['val_acc']:.3f}"
                )

        path = fit_imitation(self.bags, model_name, out, seed, config=config, on_epoch=on_epoch)
        self.get_logger().info(
            f"fitted in {int(last['epoch'])} epochs (last validation accuracy "
            f"{last['val_acc']:.3f}): {path}"
        )
        self.publish_model(1, path.read_bytes())

    # --- executor callbacks -----------------------------------------------------------------
    def on_transition(self, msg: Transition) -> None:
        with self._pending_lock:
            self.pending.append(msg)

    def on_watch(self) -> None:
        if self.failure is not None:
            raise self.failure  # ends the spin: the process exits non-zero with the traceback

    def publish_model(self, version: int, data: bytes) -> None:
        msg = ModelUpdate(
            model_version=version,
            format=ModelUpdate.FORMAT_CHECKPOINT,
            data=data,
            crc32=zlib.crc32(data),
        )
        if self.signer is not None:
            sig = self.signer.sign(version, ModelUpdate.FORMAT_CHECKPOINT, data)
            msg.key_id, msg.signature = sig.key_id, list(sig.signature)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.update_pub.publish(msg)
        signed = f"signed by {self.signer.key_id}" if self.signer else "UNSIGNED"
        self.get_logger().info(f"published model v{version} ({len(data)} bytes, {signed})")

    def destroy_node(self) -> None:
        self._stop.set()
        self.worker.join(JOIN_TIMEOUT)
        super().destroy_node()


def main(args=None) -> None:
    ri.spin_node(LearnerNode, args)


if __name__ == "__main__":
    main()

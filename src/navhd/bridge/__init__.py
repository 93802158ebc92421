"""The bridge between the firmware's serial link and ROS 2 / zenoh, without ROS or zenoh.

`link.BridgeLink` keeps the serial link up (handshake, silence, reconnect) and sends model
updates; `gate.FirmwareGate` decides which updates from the network may reach the firmware
(navhd.model_gate: signature, newer than the firmware's model); `uploader.ModelUploader`
decides which model the firmware should run and sends it from its own thread;
`onboard.OnboardLearning` drives the firmware's on-board learning (AdaptCommands admitted by
`adapt.AdaptGate`, their answers, the read-back of its model); `chunking` checks and cuts
fixed-point blobs; `keys.KeySpace` names the zenoh keys; `zenoh_mirror` configures and
opens the zenoh session. `navhd.nodes.bridge_node` is the ROS adapter on top.
"""

from navhd.bridge.chunking import CheckedBlob, UpdateRefused, check_blob, chunk_blob, reassemble
from navhd.bridge.gate import FirmwareGate, Outcome
from navhd.bridge.keys import KeySpace, robot_from_namespace
from navhd.bridge.link import (
    BridgeLink,
    LinkConfig,
    LinkDown,
    LinkEvents,
    LinkState,
    LinkStats,
    StampMap,
    UploadResult,
)
from navhd.bridge.onboard import OnboardLearning, OnboardReply
from navhd.bridge.uploader import ModelUploader, Submitted, UploaderState

__all__ = [
    "BridgeLink",
    "CheckedBlob",
    "FirmwareGate",
    "KeySpace",
    "LinkConfig",
    "LinkDown",
    "LinkEvents",
    "LinkState",
    "LinkStats",
    "ModelUploader",
    "OnboardLearning",
    "OnboardReply",
    "Outcome",
    "StampMap",
    "Submitted",
    "UpdateRefused",
    "UploadResult",
    "UploaderState",
    "check_blob",
    "chunk_blob",
    "reassemble",
    "robot_from_namespace",
]

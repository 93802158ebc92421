"""Which of a scenario's nodes have joined the ROS graph: the runner's readiness check.

A node's process can spend many seconds importing (torch, cold page cache) before its rclpy Node
exists. A `--duration` counted from process start would then cut nodes off before they did
anything, so the runner counts it from the moment every node is visible in the graph, as seen by
a hidden node of its own (a leading underscore keeps it out of `ros2 node list`).
"""

from __future__ import annotations

import os


def join_name(namespace: str, name: str) -> str:
    """'/robot7', 'policy_node' -> '/robot7/policy_node'; the root namespace gives '/name'."""
    return f"{namespace.rstrip('/')}/{name}"


class GraphWatch:
    """A hidden rclpy node in its own context; no signal handlers, so Ctrl-C stays the runner's."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        environ = os.environ if env is None else env
        domain = environ.get("ROS_DOMAIN_ID")
        self._context = rclpy.Context()
        rclpy.init(
            context=self._context,
            domain_id=int(domain) if domain else None,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self._node = rclpy.create_node(
            f"_bringup_{os.getpid()}",
            context=self._context,
            enable_rosout=False,
            start_parameter_services=False,
            use_global_arguments=False,
        )

    def present(self) -> set[str]:
        """Fully qualified names of the nodes discovered so far (no spinning needed: the graph
        cache is filled by the middleware's own threads)."""
        return {join_name(ns, name) for name, ns in self._node.get_node_names_and_namespaces()}

    def close(self) -> None:
        self._node.destroy_node()
        self._context.try_shutdown()

    def __enter__(self) -> GraphWatch:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

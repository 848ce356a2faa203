"""
The launcher's lifecycle manager: brings the managed nodes up through their lifecycle services and reports each state.

For every (re)start of a managed node (graph.yaml ``managed: true``, started with ``autostart:=false``) a thread asks
the node's state and the transition to the next one, configure (the model load: as long as it takes, while the process
lives) then activate, asking the state again whenever an answer is slow (a request can go astray to the services of
the process a restart replaced), and tells the launcher the outcome: ``on_active`` once active, ``on_refused`` with
the reason when a transition fails (the node stays up, unconfigured: the launcher stops it and does not restart it,
as it would not restart a node that exits with the configuration status). Each state a node reaches
(``transition_event``) is printed. One rclpy context of its own, in the graph's ROS domain, spun on a thread.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

SERVICE_WAIT_S = 0.5  # a service probe; the wait goes on while the node's process lives
STATE_PATIENCE_S = 2.0  # a get_state with no answer by then is asked again (the node is busy, or it went astray)
TRANSITION_PATIENCE_S = 5.0  # then the state is asked: a model load takes longer, a lost request never ends
ANNOUNCED_STATES = ("inactive", "active", "unconfigured", "finalized")


class LifecycleDriver:
    def __init__(self, env: dict, name: str | None = None):
        import os

        import rclpy

        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env.get("ROS_DOMAIN_ID", "0") or 0))
        # one per launcher: two graphs side by side (cadenet_launch --namespace) must not share a node name
        self.node = rclpy.create_node(name or f"cadenet_launch_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._watched: set[str] = set()
        self._stop = threading.Event()
        self._spinner = threading.Thread(target=self._spin, name="lifecycle_driver", daemon=True)
        self._spinner.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # the context shut down under the spin at close
                return

    def watch(self, path: str, label: str) -> None:
        """Print each state the node at ``path`` (``/ns/name``) reaches, once per node."""
        from lifecycle_msgs.msg import TransitionEvent

        if path in self._watched:
            return
        self._watched.add(path)

        def report(event: TransitionEvent) -> None:
            if event.goal_state.label in ANNOUNCED_STATES:
                print(f"[cadenet_launch] {label}: {event.start_state.label} -> {event.goal_state.label}", flush=True)

        self.node.create_subscription(TransitionEvent, f"{path}/transition_event", report, 10)

    def bring_up(self, path: str, alive: Callable[[], bool], on_active: Callable[[], None],
                 on_refused: Callable[[str], None]) -> threading.Thread:
        """Configure, then activate, the node at ``path`` while ``alive()``; report through the callbacks."""
        thread = threading.Thread(target=self._bring_up, args=(path, alive, on_active, on_refused),
                                  name=f"bring_up{path.replace('/', '_')}", daemon=True)
        thread.start()
        return thread

    def _bring_up(self, path, alive, on_active, on_refused) -> None:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState, GetState

        get_state = self.node.create_client(GetState, f"{path}/get_state")
        change_state = self.node.create_client(ChangeState, f"{path}/change_state")
        steps = (("unconfigured", Transition.TRANSITION_CONFIGURE, "configure", "inactive"),
                 ("inactive", Transition.TRANSITION_ACTIVATE, "activate", "active"))
        try:
            for start, transition, label, goal in steps:
                while True:
                    # Asked each time, never assumed: a restarted node's services can still be matched with those of
                    # the process it replaces, whose requests go nowhere; only the live process answers, and only
                    # once its executor is free (after a transition in progress).
                    state = self._ask(get_state, GetState.Request(), alive, STATE_PATIENCE_S)
                    if not alive() or self._stop.is_set():
                        return
                    if state is None:
                        continue
                    state = state.current_state.label
                    if state == goal:
                        break
                    if state != start:
                        on_refused(f"{label} impossible from state {state}")
                        return
                    answer = self._ask(change_state, ChangeState.Request(transition=Transition(id=transition)),
                                       alive, TRANSITION_PATIENCE_S)
                    if answer is not None and not answer.success:
                        now = self._ask(get_state, GetState.Request(), alive, STATE_PATIENCE_S)
                        if now is None or now.current_state.label != goal:  # not a repeated request's refusal
                            on_refused(f"{label} failed (see its log)")
                            return
            on_active()
        finally:
            self.node.destroy_client(get_state)
            self.node.destroy_client(change_state)

    def _ask(self, client, request, alive, patience: float):
        """Return the service's answer, or None when none came within ``patience`` s (or the node died)."""
        deadline = time.monotonic() + patience
        while not client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            if not alive() or self._stop.is_set() or time.monotonic() > deadline:
                return None
        future = client.call_async(request)
        while not future.done():
            if not alive() or self._stop.is_set() or time.monotonic() > deadline:
                client.remove_pending_request(future)
                return None
            time.sleep(0.02)
        return future.result()

    def close(self) -> None:
        self._stop.set()
        self._spinner.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()

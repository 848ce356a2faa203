"""
Managed stream nodes: ROS 2 lifecycle nodes (rclpy.lifecycle) whose transitions load, start, stop and release a stream.

- configure: load the models (``configure_stream``); a failure is logged, counted (``errors.configure``) and the node
  stays unconfigured;
- activate: subscribe to the inputs (``activate_stream``) and enable the lifecycle publishers of the outputs;
- deactivate: unsubscribe (``deactivate_stream``); a frame still in the worker's hands is dropped by the disabled
  publishers, nothing is published while inactive;
- cleanup: release the models (``release_stream``); shutdown: all of it, from any state.

With ``autostart`` (the default) :func:`cadenet_common.ros.node_tools.spin_node` configures and activates the node
before it spins, so it runs as a plain node would; with ``autostart:=false`` it starts unconfigured and a lifecycle
manager drives it (``<node>/change_state``; each transition is also announced on ``<node>/transition_event``). The
node logs ``READY_MARK`` at its first activation: the supervisor's "up" means "active". /diagnostics keeps reporting
in every state, with the state as ``lifecycle_state``.
"""
from __future__ import annotations

from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn


class ManagedStreamNode(LifecycleNode):
    """A lifecycle node whose subclass implements the four stream hooks; ``errors`` must be set in its __init__."""

    refusal: str | None = None  # why the last transition failed

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        service = getattr(self, "_service_change_state", None)
        if service is not None:
            service.callback = self._refusing_invalid(service.callback)

    def _refusing_invalid(self, change_state):
        # rclpy (Jazzy) lets the error of a transition the current state does not have (configure when finalized)
        # out of its service callback, and so out of the executor: the node would die of a manager's bad request
        def answer(request, response):
            try:
                return change_state(request, response)
            except rclpy_implementation.RCLError as error:
                self.get_logger().warning(f"lifecycle: transition {request.transition.id} "
                                          f"{request.transition.label!r} refused in state {self.lifecycle_state}: "
                                          f"{str(error).split(',')[0]}")
                response.success = False
                return response
        return answer

    def configure_stream(self) -> None:
        """Load what the stream needs (models); raise to refuse the transition."""
        raise NotImplementedError

    def release_stream(self) -> None:
        """Release what configure_stream loaded (it may have loaded only part of it)."""
        raise NotImplementedError

    def activate_stream(self) -> None:
        """Subscribe to the inputs."""
        raise NotImplementedError

    def deactivate_stream(self) -> None:
        """Unsubscribe from the inputs."""
        raise NotImplementedError

    @property
    def lifecycle_state(self) -> str:
        """Return the current state's label: unconfigured, inactive, active, finalized, or a transition's."""
        return self._state_machine.current_state[1]

    def _attempt(self, transition: str, hook) -> TransitionCallbackReturn:
        # rclpy turns an exception in a transition callback into ERROR without a word: say why, count it
        try:
            hook()
        except Exception as error:
            self.refusal = f"{type(error).__name__}: {error}"
            self.errors.report(transition, f"{transition} failed: {self.refusal}")
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(f"lifecycle: {transition} done")
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = self._attempt("configure", self.configure_stream)
        if result != TransitionCallbackReturn.SUCCESS:
            self._release_quietly()
        return result

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = self._attempt("activate", self.activate_stream)
        if result != TransitionCallbackReturn.SUCCESS:
            return result
        return super().on_activate(state)  # enables the lifecycle publishers

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        super().on_deactivate(state)  # the publishers first: a frame in flight is not published
        return self._attempt("deactivate", self.deactivate_stream)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._attempt("cleanup", self.release_stream)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if state.label == "active":
            self.on_deactivate(state)  # a deactivate's own steps; one that fails is counted and shutdown goes on
        self._release_quietly()
        return TransitionCallbackReturn.SUCCESS

    def _release_quietly(self) -> None:
        try:
            self.release_stream()
        except Exception as error:
            self.errors.report("cleanup", f"release failed: {type(error).__name__}: {error}")

"""A ROS service whose responses are sent later, from any thread (rclpy has no deferred response).

rclcpp can defer a service response (ros2/rclcpp#1709); rclpy 7.1 (Jazzy) cannot. The usual
workaround there, an ``async`` callback that awaits the answer, is costly. An rclpy Future
that is not done yields on every await, and the executor resumes every unfinished task on each
pass of its wait loop (``Executor._wait_for_ready_callbacks``). So while a call is pending, the
executor thread runs at 100 % CPU and starves the thread computing the answer. The unfinished
task also holds its callback group: in a mutually exclusive group no other callback runs.

:class:`DeferredService` takes each request with a plain callback that returns at once, so no task
is left in the executor. Right after the callback, rclpy's executor calls the service's
``send_response(response, header)`` (``Executor._take_service``). This class replaces that method
on its own Service instance: the replacement keeps the request's header instead of sending. The
answer, given whenever it is ready, is then sent with that header (:meth:`PendingCall.respond`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile


class PendingCall:
    """One request of a :class:`DeferredService`; :meth:`respond` answers it once, from any thread
    (before or after rclpy hands over the request's header: whichever comes last sends)."""

    def __init__(self, send: Callable[[object, object], None]):
        self._send = send
        self._lock = threading.Lock()
        self._header = None
        self._response = None
        self._sent = False

    def respond(self, response) -> None:
        with self._lock:
            self._response = response
            self._send_when_complete()

    def bind(self, header) -> None:
        with self._lock:
            self._header = header
            self._send_when_complete()

    def _send_when_complete(self) -> None:
        if self._sent or self._header is None or self._response is None:
            return
        self._sent = True
        self._send(self._response, self._header)


class DeferredService:
    """Service ``name`` of ``node``: ``on_request(request, call)`` must return at once; the
    response goes out when ``call.respond(response)`` is called (any thread, any time before the
    node is destroyed)."""

    def __init__(self, node: Node, srv_type, name: str,
                 on_request: Callable[[object, PendingCall], None], qos_profile: QoSProfile):
        self._on_request = on_request
        self._calls: dict[int, PendingCall] = {}   # by id() of the placeholder response
        self.service = node.create_service(srv_type, name, self._take, qos_profile=qos_profile)
        self._send = self.service.send_response
        self.service.send_response = self._keep_header

    def _take(self, request, placeholder):
        call = PendingCall(self._send)
        self._calls[id(placeholder)] = call
        self._on_request(request, call)
        return placeholder   # rclpy passes it to send_response with the request's header

    def _keep_header(self, placeholder, header) -> None:
        self._calls.pop(id(placeholder)).bind(header)

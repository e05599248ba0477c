"""What every ntuhr node runs on: the node runner, executors, QoS, diagnostics, parameters.

* :func:`run_node`: the Jazzy-safe main (init, build, spin, always clean up; exit 2 on bad
  parameters) in the executor :func:`make_executor` picks;
* the QoS profiles of the interface contract (``QOS_LATCHED``, ``QOS_SENSOR``, ...);
* :class:`Diagnostics`: the node's status and counters on ``/diagnostics``;
* :func:`declare_parameters`: the one way a node declares its parameters, from a table
  ``{name: (default, description, descriptor extras)}`` with :func:`float_range` /
  :func:`int_range`;
* :class:`LatestWorker`: one thread that works on the newest job only (the stereo, faces and
  planner nodes hand their heavy work to it so that callbacks stay short);
* :class:`RawBatch`: raw subscriptions served together, one executor wake-up per burst of
  messages instead of one per message (the state node's 500 sensor messages a second).

Message conversions live in :mod:`ntuhr_bringup.conversions`.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading
import traceback
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, Generic, TypeVar

from ntuhr_bringup.env import configure_environment

configure_environment()  # before rclpy creates any participant in this process

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.exceptions import InvalidHandle  # noqa: E402
from rclpy.executors import (  # noqa: E402
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

__all__ = [
    "EXECUTORS",
    "EXECUTOR_VAR",
    "QOS_DEFAULT",
    "QOS_LATCHED",
    "QOS_RECORD",
    "QOS_SENSOR",
    "QOS_STREAM",
    "Diagnostics",
    "LatestWorker",
    "RawBatch",
    "cli_session",
    "config_from_parameters",
    "declare_parameters",
    "executor_kind",
    "float_range",
    "int_range",
    "make_executor",
    "run_node",
    "spin_until",
]

# --------------------------------------------------------------------------------------
# QoS of the interface contract
# --------------------------------------------------------------------------------------

#: /map, /robot_description: late subscribers get the last message.
QOS_LATCHED = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Images, depth, points, joint states. Reliable publishers serve both reliable and
#: best-effort subscribers (the reverse matches nothing).
QOS_SENSOR = QoSProfile(
    depth=5,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
QOS_DEFAULT = QoSProfile(
    depth=10,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: /tf (tf2_ros's depth) and the robot's senses (/imu, /joint_states, the sole wrenches, at
#: 100-200 Hz): deep enough that a reader busy for half a second loses nothing.
QOS_STREAM = QoSProfile(
    depth=100,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: A recorder loses nothing (measured: reliable KEEP_ALL lost nothing at 1 kHz).
QOS_RECORD = QoSProfile(
    depth=1000,
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


# --------------------------------------------------------------------------------------
# /diagnostics
# --------------------------------------------------------------------------------------

_LEVELS = {
    "ok": DiagnosticStatus.OK,
    "warn": DiagnosticStatus.WARN,
    "error": DiagnosticStatus.ERROR,
    "stale": DiagnosticStatus.STALE,
}


_PID = os.getpid()


class Diagnostics:
    """The node's status on ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``).

    The status is published at once when its level or message changes, and every
    ``period_s`` with the named counters (``count``) and the latest values among its
    key/values: a node that sets the same status with new values at its input's rate (the
    mapping node for each depth frame) sends them once a period, not once a frame (each
    publish is a DiagnosticArray conversion, ~0.3 ms, and a callback in every reader of
    ``/diagnostics``). With ``period_s`` 0 (no timer) every set is published. Thread-safe:
    workers set it too.
    """

    def __init__(
        self,
        node: Node,
        name: str | None = None,
        *,
        hardware_id: str = "ntuhr",
        period_s: float = 1.0,
    ) -> None:
        self._node = node
        self._name = name or f"{node.get_name()}"
        self._hardware_id = hardware_id
        self._lock = threading.Lock()
        self._level = DiagnosticStatus.OK
        self._message = "starting"
        self._values: dict[str, str] = {}
        self._counters: dict[str, int] = {}
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", QOS_DEFAULT)
        # A steady clock: with use_sim_time and no /clock yet (or a paused simulation) the
        # node's own clock stands still, and its status must still be heard.
        self._timer = (
            node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))
            if period_s > 0
            else None
        )

    @property
    def level(self) -> int:
        return int.from_bytes(self._level, "little") if isinstance(self._level, bytes) else int(self._level)

    @property
    def message(self) -> str:
        return self._message

    def counter(self, key: str) -> int:
        with self._lock:
            return self._counters.get(key, 0)

    def value(self, key: str) -> str | None:
        """The latest value published under ``key`` (None: never set)."""
        with self._lock:
            return self._values.get(key)

    def ok(self, message: str, **values: Any) -> None:
        self.set("ok", message, **values)

    def warn(self, message: str, **values: Any) -> None:
        self.set("warn", message, **values)

    def error(self, message: str, **values: Any) -> None:
        self.set("error", message, **values)

    def set(self, level: str, message: str, **values: Any) -> None:
        with self._lock:
            changed = self._timer is None or _LEVELS[level] != self._level or message != self._message
            self._level = _LEVELS[level]
            self._message = message
            self._values.update({k: str(v) for k, v in values.items()})
        if changed:
            self.publish()

    def count(self, key: str, n: int = 1) -> int:
        with self._lock:
            self._counters[key] = self._counters.get(key, 0) + n
            return self._counters[key]

    def publish(self) -> None:
        with self._lock:
            # the pid lets bringup tell a restarted node from the stale graph entry of a dead one
            values = {**self._values, **{k: str(v) for k, v in self._counters.items()}, "pid": str(_PID)}
            status = DiagnosticStatus(
                level=self._level,
                name=self._name,
                message=self._message,
                hardware_id=self._hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in sorted(values.items())],
            )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        try:
            self._pub.publish(msg)
        except Exception:  # context shut down while a worker reports: nothing to tell
            pass


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------


def float_range(lo: float, hi: float) -> list[FloatingPointRange]:
    """``ParameterDescriptor.floating_point_range`` for [lo, hi]."""
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def int_range(lo: int, hi: int) -> list[IntegerRange]:
    """``ParameterDescriptor.integer_range`` for [lo, hi] in steps of 1."""
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


def declare_parameters(node: Node, table: dict[str, tuple[Any, str, dict]]) -> dict[str, Any]:
    """Declare a node's parameters from its table {name: (default, description, descriptor
    extras such as ``read_only`` or ``floating_point_range``)}; returns {name: value}, the
    values the node was started with (overrides and parameter files applied)."""
    for name, (default, text, extra) in table.items():
        node.declare_parameter(name, default, ParameterDescriptor(description=text, **extra))
    return {name: node.get_parameter(name).value for name in table}


C = TypeVar("C")

_CASTS: dict[type, Callable[[Any], Any]] = {bool: bool, int: int, float: float, str: str}


def config_from_parameters(cls: type[C], values: Mapping[str, Any], names: Iterable[str] = (), *,
                           renamed: Mapping[str, str] | None = None, **given: Any) -> C:
    """A core's frozen config dataclass from a node's parameter values.

    ``names``: fields that take the parameter of their own name; ``renamed``: {field:
    parameter} for the others; ``given``: fields set directly (nested configs, values the
    node derives). A value is cast to its field's type where that is bool, int, float or str
    (a ROS integer into a float field, ``numpy`` scalars), so the config compares and prints
    as the core's own defaults do. The config's ``__post_init__`` checks the values: its error (a
    ``ValueError`` naming the value) is the node's refusal to start or to take a change.
    """
    try:
        hints = typing.get_type_hints(cls)
    except (NameError, TypeError):  # an annotation that does not resolve here: the defaults say
        hints = {}
    types = {f.name: hints.get(f.name, type(f.default)) for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    fields = {**{n: n for n in names}, **(renamed or {})}
    unknown = sorted(set(fields) - set(types))
    if unknown:
        raise TypeError(f"{cls.__name__} has no field {', '.join(unknown)}")
    kwargs = {}
    for field, param in fields.items():
        cast = _CASTS.get(types[field])
        kwargs[field] = cast(values[param]) if cast is not None else values[param]
    return cls(**kwargs, **given)


# --------------------------------------------------------------------------------------
# Node runner
# --------------------------------------------------------------------------------------


def _interrupt_until(ros_up: threading.Event) -> None:
    """Python's SIGINT handler in a node process: a ``KeyboardInterrupt`` until rclpy is up.

    Afterwards rclpy's own handler (installed by ``rclpy.init``, it calls this one) shuts the
    context down, which ends the spin, as it does for SIGTERM. A ``KeyboardInterrupt`` on top
    would be raised wherever the main thread happens to be when Python gets to it: in the
    clean-up, even inside the ``signal.signal`` call that ignores further signals, and the
    process then dies by SIGINT (-2) instead of exiting 0.
    """
    if not ros_up.is_set():
        raise KeyboardInterrupt


#: names the executor every node of this runner spins in (see :func:`executor_kind`)
EXECUTOR_VAR = "NTUHR_EXECUTOR"
EXECUTORS = ("single", "events", "multi")


def executor_kind(kind: str | None = None) -> str:
    """The executor a node spins in: ``kind``, else ``$NTUHR_EXECUTOR``, else ``single``.

    ``single``: rclpy's SingleThreadedExecutor. Callbacks run one at a time in the spinning
    thread; every ntuhr node keeps its callbacks short and does its heavy work (physics,
    matching, face tracking, planning) in its own worker thread.
    ``multi``: the MultiThreadedExecutor. In the installed rclpy it busy-yields (ros2/rclpy
    issue 1452, fixed upstream by PR 1547): while a submitted callback has not started in its
    pool thread, ``_wait_for_ready_callbacks`` returns it again at once instead of waiting. In
    a node whose worker holds the GIL most of the time (the physics, the matcher) a pool
    thread waits milliseconds for the GIL before it starts, and the spinning thread burned
    40-80 % of a core in the simulation and stereo nodes that way.
    ``events``: ``rclpy.experimental.EventsExecutor`` (single-threaded, C++ event queue).
    """
    value = (kind if kind is not None else os.environ.get(EXECUTOR_VAR, "")).strip().lower() or "single"
    if value not in EXECUTORS:
        raise ValueError(f"executor {value!r} (${EXECUTOR_VAR}) must be one of {', '.join(EXECUTORS)}")
    return value


def make_executor(kind: str | None = None, *, num_threads: int = 2, context: Any = None) -> Executor:
    """A new executor of :func:`executor_kind` (``num_threads`` is for ``multi``)."""
    value = executor_kind(kind)
    if value == "multi":
        return MultiThreadedExecutor(num_threads=num_threads, context=context)
    if value == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def run_node(
    node_factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    num_threads: int = 2,
    executor_name: str | None = None,
) -> int:
    """The Jazzy-safe main: init, build the node, spin, and always clean up.

    The node spins in :func:`make_executor` (``executor_name``, default ``$NTUHR_EXECUTOR``
    or ``single``). SIGINT and SIGTERM end the spin (``KeyboardInterrupt`` /
    ``ExternalShutdownException``) and the process exits 0. A node that fails to build (bad
    parameters) exits 2 with the reason on stderr.
    """
    configure_environment()
    try:
        kind = executor_kind(executor_name)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    ros_up = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, lambda *_: _interrupt_until(ros_up))
    rclpy.init(args=list(args) if args is not None else sys.argv)
    ros_up.set()
    node: Node | None = None
    executor = make_executor(kind, num_threads=num_threads)
    code = 0
    from rclpy.exceptions import ParameterException  # a value outside its declared range, ...

    try:
        try:
            node = node_factory()
        except (ValueError, TypeError, FileNotFoundError, ParameterException) as exc:
            if not rclpy.ok():
                return 0  # a stop signal came while the node was being built
            print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line
            return 2
        except Exception:
            if not rclpy.ok():
                return 0  # the signal handler shut the context down under the constructor
            raise
        executor.add_node(node)
        try:
            executor.spin()
        except _rclpy.RCLError:
            # SIGTERM: rclpy's handler shut the context down while the SingleThreadedExecutor
            # was building its wait set ("the given context is not valid"): a clean stop
            if rclpy.ok():
                raise
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # One signal stops the node; a second one (or the KeyboardInterrupt that Python
        # still owes for the first) must not cut the clean-up short.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        try:
            executor.shutdown(timeout_sec=2.0)
            if node is not None:
                shutdown = getattr(node, "shutdown", None)
                if callable(shutdown):
                    shutdown()
                node.destroy_node()
        except KeyboardInterrupt:
            pass
        rclpy.try_shutdown()
    return code


# --------------------------------------------------------------------------------------
# The latest-only worker
# --------------------------------------------------------------------------------------

J = TypeVar("J")


class LatestWorker(Generic[J]):
    """One thread that runs ``work(job)`` on the newest job handed to it, one at a time.

    :meth:`submit` never blocks the caller (a subscription callback): a job still waiting
    when a newer one comes is replaced, and counted in :attr:`replaced`. ``on_start`` runs in
    the thread before the first job (a warm-up: compiled kernels, caches). An exception that
    ``work`` lets out is handed to ``on_error`` (default: re-raised into the thread's
    excepthook-style print on stderr), and the thread goes on with the next job. :meth:`close` lets the running
    job finish, drops a waiting one and joins the thread.
    """

    def __init__(
        self,
        work: Callable[[J], None],
        *,
        name: str,
        on_start: Callable[[], None] | None = None,
        on_error: Callable[[Exception], None] | None = None,
    ) -> None:
        self._work = work
        self._on_start = on_start
        self._on_error = on_error
        self._wake = threading.Condition()
        self._job: tuple[J] | None = None  # a 1-tuple, so that None can be a job
        self._closed = False
        self.replaced = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def closed(self) -> bool:
        return self._closed

    def submit(self, job: J) -> bool:
        """Hand ``job`` over; True if it replaced one that had not started (False once closed)."""
        with self._wake:
            if self._closed:
                return False
            replaced = self._job is not None
            if replaced:
                self.replaced += 1
            self._job = (job,)
            self._wake.notify()
        return replaced

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the thread after the job it runs (a waiting one is dropped); idempotent."""
        with self._wake:
            self._closed = True
            self._job = None
            self._wake.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        if self._on_start is not None:
            self._guarded(self._on_start)
        while True:
            with self._wake:
                while self._job is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                (job,), self._job = self._job, None
            self._guarded(self._work, job)

    def _guarded(self, fn: Callable[..., None], *args: Any) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - the thread must outlive a failing job
            if self._on_error is None:
                traceback.print_exc()
            else:
                self._on_error(exc)


# --------------------------------------------------------------------------------------
# Raw subscriptions served in batches
# --------------------------------------------------------------------------------------


class RawBatch:
    """Raw (``bytes``) subscriptions whose messages are served together.

    rclpy's executor wakes up once per message, and each wake-up rebuilds and waits on a
    wait set of every entity of the node, in Python. A publisher that sends several topics
    at the same instant (the simulation's control tick: ``/imu``, ``/joint_states`` and both
    sole wrenches) costs one such cycle per message. Here, whenever the executor runs one of the
    batch's callbacks, the batch then takes every message already waiting on all its
    subscriptions (the take the executor itself does, without the wait set) and hands each
    to its callback, up to ``max_batch`` per call, so that a burst costs about one cycle. The
    executor later finds nothing left on the ones taken (a take that returns nothing) and
    moves on. Messages of one topic keep their order; between topics the order is the
    batch's (the order :meth:`add` was called in), as it is DDS's anyway.

    Callbacks run in the executor's thread, as they would; an exception one lets out goes
    to the executor, as it would. Measured on the state node (``benchmarks/state_node_cpu.py``,
    docs/realtime.md): ~50 us of CPU per wake-up saved, x0.92 of the node's CPU; most of a
    message's cost is below the executor (Fast DDS receiving it).
    """

    def __init__(self, node: Node, *, max_batch: int = 64) -> None:
        if max_batch < 1:
            raise ValueError(f"max_batch {max_batch} must be at least 1")
        self._node = node
        self._max_batch = int(max_batch)
        self._members: list[tuple[Any, Callable[[bytes], None]]] = []
        self._serving = False
        self.taken = 0  #: messages served by the batch's own takes (not by the executor)

    def add(self, msg_type: Any, topic: str, callback: Callable[[bytes], None], qos: QoSProfile) -> Any:
        """Subscribe ``topic`` raw; ``callback(data: bytes)`` gets each message. Returns the subscription."""
        index = len(self._members)

        def first(data: bytes) -> None:
            self._members[index][1](data)
            self.serve()

        sub = self._node.create_subscription(msg_type, topic, first, qos, raw=True)
        self._members.append((sub, callback))
        return sub

    def wrap(self, wrapper: Callable[[Callable[[bytes], None]], Callable[[bytes], None]]) -> None:
        """Replace each callback ``cb`` by ``wrapper(cb)`` (a benchmark counting what is served)."""
        self._members = [(sub, wrapper(cb)) for sub, cb in self._members]

    def serve(self) -> int:
        """Take and serve what waits on the batch's subscriptions now (a round over all of
        them until none has any, at most ``max_batch`` messages); returns how many."""
        if self._serving:  # a callback that calls serve() itself
            return 0
        self._serving = True
        served = 0
        try:
            more = True
            while more:
                more = False
                for sub, callback in self._members:
                    if served >= self._max_batch:
                        return served
                    data = _take_raw(sub)
                    if data is not None:
                        served += 1
                        more = True
                        callback(data)
        finally:
            self._serving = False
            self.taken += served
        return served


def _take_raw(sub: Any) -> bytes | None:
    """The next serialised message waiting on a raw subscription, or None (what rclpy's
    executor does in ``_take_subscription``)."""
    try:
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, True)
    except InvalidHandle:  # destroyed meanwhile (shutting down)
        return None
    return None if got is None else got[0]


# --------------------------------------------------------------------------------------
# rclpy in a CLI process (bag record, bag play)
# --------------------------------------------------------------------------------------


@contextmanager
def cli_session(stop: threading.Event) -> Iterator[SingleThreadedExecutor]:
    """rclpy for a CLI command that owns its process: SIGINT / SIGTERM set ``stop`` (rclpy
    installs no handler of its own, so the command finishes its job, e.g. closes a bag,
    before it exits), and the executor it yields is shut down, and rclpy with it, on the way
    out whatever happened, the nodes added to it destroyed after it (in this order, as
    :func:`run_node` does)."""

    def handler(signum, frame):  # noqa: ARG001 - signal handler signature
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    configure_environment()
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor()
    try:
        yield executor
    finally:
        nodes = executor.get_nodes()
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


def spin_until(executor: Executor, stop: threading.Event, *, step_s: float = 0.05) -> None:
    """Spin ``executor`` in steps of ``step_s`` until ``stop`` is set (or the context ends)."""
    while not stop.is_set():
        try:
            executor.spin_once(timeout_sec=step_s)
        except Exception:  # noqa: BLE001 - the context was shut down under the spin
            return

"""
Build a replacement aside and swap it in when ready: a parameter change never stalls a stream.

A new master curve takes seconds (energy) to tens of seconds (paper). Built inside a
set-parameters callback it holds the node's one executor thread, and the 1 kHz
``injection_force`` stream stopped for 2.8 s to 25 s. Here the build runs in a worker thread
while the old object keeps serving; the finished object is handed to ``on_ready`` and a failed
build to ``on_failed`` (the node then keeps the old object and says why). A newer request
supersedes an older one still building: only the newest result is handed over.

The master curve itself is not solved in that thread: a worker thread shares the GIL with the
node's stream, and a build in it still gave injection_force gaps of 25 ms (energy; 7 ms without
a rebuild). :meth:`AsideBuilder.master_curve` has it fetched in a child process
(:mod:`.child_process`: from the disk cache, or built and written there) and only the finished
curve comes back, a few kB to unpickle; the rest of a build (the model's small objects, a
sensor chain) takes a few ms of the thread. A newer request or the node's shutdown ends a child
still building at once.

Threads of the node still share the GIL with its executor thread; the process's switch interval
is set short (:data:`SWITCH_INTERVAL_S`, in :func:`cell_injection.nodes.runtime.run_node`) so a
thread that wakes waits at most about that long for another, instead of CPython's default 5 ms.
"""

from __future__ import annotations

import threading

from .child_process import ChildFailed, ChildProcess
from .parameters import table_changes

SWITCH_INTERVAL_S = 0.0005


class RebuiltAside:
    """
    Mixin of a node whose model is rebuilt aside (``self._builder``, an :class:`AsideBuilder`):
    a failed build keeps the model in service and puts the parameters back (:func:`put_back`).
    The node names what it builds (``_BUILT``), which parameters a build takes (``_BUILD_KEYS``)
    and what the model in service was built from (``_serving_values()``); its set-parameters
    callback starts from ``_proposed_values()``.
    """

    _BUILT = "model"
    _BUILD_KEYS: tuple = ()

    def _serving_values(self) -> dict:
        raise NotImplementedError

    def _proposed_values(self, changed, table) -> dict | None:
        """
        The node's values as a parameter change would leave them (its ``table``'s names only),
        or None when the change touches none of them (``use_sim_time`` is rclpy's) or is the
        node's own put-back after a failed build.
        """
        mine = table_changes(table, changed)
        if not mine or self._reverting:
            return None
        return {**self._target_values, **mine}

    def _build_failed(self, label, exc):
        """Keep the model in service and put its parameters back (in the executor's thread)."""
        self.get_logger().error(f"{label}: cannot build the {self._BUILT} "
                                f"({type(exc).__name__}: {exc}); the previous {self._BUILT} "
                                f"stays in service")
        old = dict(self._serving_values())
        self._target_values = dict(old)
        put_back(self, old, self._BUILD_KEYS)

    @property
    def rebuilding(self) -> bool:
        """True while a new model is being built aside."""
        return self._builder.busy

    def close(self):
        self._builder.close()


def put_back(node, values: dict, names) -> None:
    """
    After a failed build: set the node's parameters ``names`` back to ``values`` (what the model
    in service was built from), as a task of the node's executor, with ``node._reverting`` true
    while it runs (the node's set-parameters callback then takes them without a rebuild).
    """
    from rclpy.parameter import Parameter

    back = [Parameter(k, value=values[k]) for k in names if k in values]

    def revert():
        node._reverting = True
        try:
            node.set_parameters(back)
        finally:
            node._reverting = False
    node.executor.create_task(revert)


class BuildCancelled(RuntimeError):
    """A build ended because a newer one superseded it or the node is closing."""


class AsideBuilder:
    """
    One worker thread at a time; ``submit(build, label)`` returns at once. ``build()`` runs in
    that thread and may hand its CPU-bound part to a child process (:meth:`in_child`,
    :meth:`master_curve`).
    """

    def __init__(self, on_ready, on_failed, name: str = "aside_build"):
        self._on_ready, self._on_failed, self._name = on_ready, on_failed, name
        self._lock = threading.Lock()
        self._generation = 0
        self._threads: list[threading.Thread] = []
        self._children: dict[int, ChildProcess] = {}      # generation -> its build process
        self._local = threading.local()                   # the generation a thread builds
        self._closed = False

    @property
    def busy(self) -> bool:
        """True while a build runs."""
        with self._lock:
            return any(t.is_alive() for t in self._threads)

    @property
    def child_pids(self) -> list[int]:
        """The build processes running now (for tests and diagnostics)."""
        with self._lock:
            return [c.pid for c in self._children.values() if c.alive]

    def submit(self, build, label: str = ""):
        with self._lock:
            if self._closed:
                return
            self._generation += 1
            gen = self._generation
            th = threading.Thread(target=self._run, args=(gen, build, label), daemon=True,
                                  name=f"{self._name} {gen}")
            self._threads = [t for t in self._threads if t.is_alive()] + [th]
            superseded = [c for g, c in self._children.items() if g < gen]
        for child in superseded:          # an older build still in its process: not needed
            child.end()
        th.start()

    def in_child(self, fn, *args):
        """
        ``fn(*args)`` run in a child process (:class:`.child_process.ChildProcess`), from a
        ``build()``: its value, or :class:`.child_process.ChildFailed` with the reason (or
        :class:`BuildCancelled` when the build was superseded or the builder closed meanwhile).
        """
        gen = getattr(self._local, "generation", None)
        if self._cancelled(gen):
            raise BuildCancelled(f"{self._name}: superseded or closing")
        child = ChildProcess(fn, *args, name=f"{self._name} {gen or ''}".strip())
        key = gen if gen is not None else id(child)
        with self._lock:
            self._children[key] = child
        try:
            if self._cancelled(gen):         # superseded or closed while the child started
                child.end()
            return child.result()
        except ChildFailed:
            if self._cancelled(gen):
                raise BuildCancelled(f"{self._name}: superseded or closing") from None
            raise
        finally:
            with self._lock:
                self._children.pop(key, None)

    def _cancelled(self, gen) -> bool:
        with self._lock:
            return self._closed or (gen is not None and gen != self._generation)

    def master_curve(self, model):
        """
        ``model`` with its master curve in memory, fetched in a child process (see the module
        docstring); a model whose curve is in memory already, or that is no
        :class:`~cell_injection.mechanics.CellModel` (a test's stand-in), is returned as it is.
        """
        from ..mechanics.model import CellModel, fetch_master_curve

        if not isinstance(model, CellModel) or model.master_curve_in_memory:
            return model
        key, curve, origin = self.in_child(fetch_master_curve, model)
        model.use_master_curve(curve, key, f"{origin} (in a build process)")
        return model

    def _run(self, gen, build, label):
        self._local.generation = gen
        try:
            result = build()
        except BuildCancelled:
            return
        except Exception as exc:         # a failed build is reported, never raised in a thread
            with self._lock:
                current = gen == self._generation and not self._closed
            if current:
                self._on_failed(label, exc)
            return
        with self._lock:
            current = gen == self._generation and not self._closed
        if current:
            self._on_ready(label, result)

    def close(self, timeout_s: float = 0.5):
        """
        Hand nothing over any more: end the build processes at once, wait briefly for the
        build threads (they are daemons).
        """
        with self._lock:
            self._closed = True
            threads = list(self._threads)
            children = list(self._children.values())
        for child in children:
            child.end()
        for t in threads:
            t.join(timeout_s)

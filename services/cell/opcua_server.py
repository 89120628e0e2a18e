"""The cell's OPC UA server (asyncua), after OPC 40100-1 Machine Vision.

    [line controller] --OPC UA--> [asyncua server: own thread, own asyncio loop]
        method call --(fn, Future) via a queued Qt signal--> [CellControl, Qt thread]
        <--Future result / Refused-- (awaited with asyncio.wrap_future)
    [CellControl signals, Qt thread] --run_coroutine_threadsafe--> variable writes, events

Why a thread of its own: the cell's links, workers and sequence are QObjects on Qt's
event loop, and asyncua is asyncio. Running asyncio inside Qt's loop would need a
third-party loop bridge and would let a slow client stall the links; instead the
server's loop runs in its thread and the two meet only through thread-safe hand-overs:
a method handler emits a queued signal carrying a callable and a
``concurrent.futures.Future``; the callable runs in the Qt thread and completes the
future (at once, or when the pick ends); the handler awaits it. State, results and
counters go the other way with ``asyncio.run_coroutine_threadsafe``. Nothing of Qt is
touched from the server thread and nothing of asyncua from the Qt thread.

The address space (``docs/opcua.md``): ``Objects/Gripsight`` (our namespace
``urn:gripsight:cell``) holds the OPC 40100-1 parts by their browse names
(VisionStateMachine with VisionAutomaticModeStateMachine, RecipeManagement,
ResultManagement, DiagnosticLevel) and Gripsight's own: the methods
Identify, Measure, Pick, PickAll, Stop, Reset, the variables State, link states,
LastResult, counters, and the ResultReadyEventType event.
"""

from __future__ import annotations

import asyncio
import datetime as _dt
import logging
import math
import threading
from concurrent.futures import Future
from pathlib import Path

from asyncua import Server, ua
from PySide6 import QtCore

from services.cell.control import CellControl, CellResult, Refused
from services.cell.security import (
    CALLER,
    POLICIES,
    CellRuleset,
    CellUserManager,
    ServerConfigError,
    UserStore,
    check_endpoint,
    ensure_certificate,
)

__all__ = ["CellServer", "NAMESPACE_URI", "ServerConfigError"]

NAMESPACE_URI = "urn:gripsight:cell"
_log = logging.getLogger("gripsight.opcua")
_D, _S, _U, _B = (ua.VariantType.Double, ua.VariantType.String, ua.VariantType.UInt32,
                  ua.VariantType.Boolean)
#: (browse name, variant type, CellResult -> value) of LastResult and the result event
_RESULT_FIELDS = (
    ("Kind", _S, lambda r: r.kind), ("Model", _S, lambda r: r.model),
    ("Result", _S, lambda r: r.result), ("Step", _S, lambda r: r.step),
    ("Error", _S, lambda r: r.error),
    ("X", _D, lambda r: r.x), ("Y", _D, lambda r: r.y), ("Z", _D, lambda r: r.z),
    ("SigmaX", _D, lambda r: r.sigma[0]), ("SigmaY", _D, lambda r: r.sigma[1]),
    ("SigmaZ", _D, lambda r: r.sigma[2]),
    ("CentreX", _D, lambda r: r.centre_px[0]), ("CentreY", _D, lambda r: r.centre_px[1]),
    ("AngleDeg", _D, lambda r: r.angle_deg), ("Inliers", _U, lambda r: r.inliers),
    ("ColourScore", _D, lambda r: r.colour_score), ("Candidates", _U, lambda r: r.candidates),
    ("CycleTimeS", _D, lambda r: r.cycle_time_s), ("ResultTime", _S, lambda r: r.time),
)
_COUNTERS = ("Identifications", "Measurements", "Picks", "PicksSucceeded", "PicksFailed",
             "Refusals")


def _arg(name: str, vtype, text: str) -> ua.Argument:
    a = ua.Argument()
    a.Name = name
    a.DataType = ua.NodeId(vtype.value)
    a.ValueRank = -1
    a.Description = ua.LocalizedText(text)
    return a


class _QtHandOver(QtCore.QObject):
    """Lives in the Qt thread; runs the callables the server thread hands over."""

    job = QtCore.Signal(object)

    def __init__(self) -> None:
        super().__init__()
        self.job.connect(self._run, QtCore.Qt.ConnectionType.QueuedConnection)

    @QtCore.Slot(object)
    def _run(self, item) -> None:
        fn, fut, who = item
        try:
            fn(fut, who)
        except Exception as exc:  # a bug must answer the client, not hang its call
            _log.exception("cell command failed")
            if not fut.done():
                fut.set_exception(Refused("BadInternalError", f"{type(exc).__name__}: {exc}"))


class CellServer(QtCore.QObject):
    """The OPC UA server of one cell, over a :class:`CellControl`.

    Parameters
    ----------
    control : CellControl
    endpoint : str
        ``opc.tcp://HOST:PORT`` (port 0: any free port; :attr:`endpoint` says which).
    security : str
        ``"none"`` or a key of :data:`services.cell.security.POLICIES` (SignAndEncrypt).
    data_dir : Path
        Where ``opcua/`` (certificate, key, users.json) lives.
    allow_anonymous : bool
    name : str
        The application name clients see.

    Signals
    -------
    clients_changed(object)
        The activated sessions, a list of ``"user@host:port"``.
    serving(str)
        The endpoint, once the server answers (after :meth:`begin`).
    failed(str)
        Why the server did not start, or stopped by itself.
    log(str, str)
    """

    clients_changed = QtCore.Signal(object)
    serving = QtCore.Signal(str)
    failed = QtCore.Signal(str)
    log = QtCore.Signal(str, str)

    def __init__(self, control: CellControl, *, endpoint: str, security: str = "none",
                 data_dir: Path, allow_anonymous: bool = True, name: str = "Gripsight cell",
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.control = control
        self.users = UserStore(Path(data_dir) / "opcua" / "users.json")
        self._host, self._port = check_endpoint(endpoint, security, self.users)
        self.security, self.allow_anonymous, self.name = security, allow_anonymous, name
        self._data_dir = Path(data_dir)
        self.endpoint = endpoint
        self._hand_over = _QtHandOver()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._nodes: dict[str, object] = {}
        self._clients: list[str] = []
        self._initial = None
        for sig, slot in ((control.state_changed, self._on_state),
                          (control.links_changed, self._on_links),
                          (control.result_ready, self._on_result),
                          (control.counters_changed, self._on_counters),
                          (control.recipes_changed, self._on_recipes)):
            sig.connect(slot)
        self.serving.connect(self._resync)

    # --- lifecycle (Qt thread) ----------------------------------------------------------
    def start(self, timeout_s: float = 30.0) -> str:
        """Start serving; returns the endpoint URL. Raises ServerConfigError if it cannot."""
        self.begin()
        return self.wait_started(timeout_s)

    def begin(self) -> None:
        """Start the server thread (loading the address space takes a few seconds: the
        cell's links may come up meanwhile); :meth:`wait_started` waits for it."""
        c = self.control
        self._initial = (c.state(), c.links(), c.recipes(), dict(c.counters))
        self._thread = threading.Thread(target=self._thread_main, name="opcua-server",
                                        daemon=True)
        self._thread.start()

    def wait_started(self, timeout_s: float = 30.0) -> str:
        if not self._ready.wait(timeout_s):
            self.stop()
            raise ServerConfigError(f"the OPC UA server did not start in {timeout_s:g} s")
        if self._error is not None:
            self._thread.join(5.0)
            raise ServerConfigError(f"the OPC UA server did not start on {self.endpoint}: "
                                    f"{self._error}") from self._error
        return self.endpoint

    @QtCore.Slot(str)
    def _resync(self, _endpoint: str = "") -> None:
        """What changed while the address space was built (Qt thread)."""
        self._on_state(*self.control.state())
        self._on_links(self.control.links())
        self._on_recipes(self.control.recipes())
        self._on_counters(dict(self.control.counters))

    def stop(self, timeout_s: float = 30.0) -> None:
        """Close every session and stop the thread (call after ``control.shutdown()``);
        also while the server is still starting (it stops once started)."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    @property
    def clients(self) -> list[str]:
        return list(self._clients)

    # --- server thread ------------------------------------------------------------------
    def _thread_main(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # start failed: start() raises it in the Qt thread
            self._error = exc
            self.failed.emit(f"{type(exc).__name__}: {exc}")
        finally:
            self._ready.set()

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        server = await self._build()
        if self._stopping.is_set():
            return
        async with server:
            self._server = server
            if self._port == 0:
                self._port = server.bserver._server.sockets[0].getsockname()[1]
                self.endpoint = f"opc.tcp://{self._host}:{self._port}"
            self._ready.set()
            self.serving.emit(self.endpoint)
            watch = asyncio.create_task(self._watch_sessions())
            while not self._stopping.is_set():  # set from the Qt thread by stop()
                await asyncio.sleep(0.1)
            watch.cancel()

    async def _build(self) -> Server:
        secured = self.security != "none"
        server = Server(user_manager=CellUserManager(
            self.users, secured=secured, allow_anonymous=self.allow_anonymous,
            on_refused=lambda who: self.log.emit("warning", f"opcua: session of {who!r} "
                                                 "refused (unknown user or wrong password)")))
        await server.init()
        server.set_server_name(self.name)
        server.set_endpoint(f"opc.tcp://{self._host}:{self._port}")
        uri = f"urn:gripsight:cell:{self._host}"
        await server.set_application_uri(uri)
        tokens = [ua.UserNameIdentityToken]
        if self.allow_anonymous:
            tokens.insert(0, ua.AnonymousIdentityToken)
        server.set_identity_tokens(tokens)
        if secured:
            cert, key = await ensure_certificate(self._data_dir / "opcua", app_uri=uri,
                                                 host=self._host)
            await server.load_certificate(cert)
            await server.load_private_key(key)
            server.set_security_policy([POLICIES[self.security]], permission_ruleset=CellRuleset())
        else:
            server.set_security_policy([ua.SecurityPolicyType.NoSecurity],
                                       permission_ruleset=CellRuleset())
        if self._port == 0:
            server.set_endpoint(f"opc.tcp://{self._host}:0")
        await self._address_space(server)
        return server

    async def _address_space(self, server: Server) -> None:
        idx = await server.register_namespace(NAMESPACE_URI)
        self._idx = idx
        (state, sub), links, recipes, counters = self._initial
        root = await server.nodes.objects.add_object(idx, "Gripsight")
        self._root = root
        n = self._nodes

        async def var(parent, name, value, vtype, key=None):
            node = await parent.add_variable(idx, name, ua.Variant(value, vtype))
            n[key or name] = node
            return node

        # OPC 40100-1: the vision system's state machine, automatic mode inside Operational
        sm = await root.add_object(idx, "VisionStateMachine")
        await var(sm, "CurrentState", state, _S, "sm.state")
        auto = await sm.add_object(idx, "VisionAutomaticModeStateMachine")
        await var(auto, "CurrentState", sub, _S, "sm.sub")
        await var(root, "State", state, _S)
        await var(root, "AutomaticModeState", sub, _S)
        # OPC 40100-1: recipes (the taught models) and their selection
        rm = await root.add_object(idx, "RecipeManagement")
        await var(rm, "Recipes", [r["name"] for r in recipes], _S, "recipes")
        await var(rm, "SelectedRecipe", "", _S, "selected")
        self._recipe_folder = await rm.add_folder(idx, "RecipeDetails")
        self._recipe_nodes: dict[str, object] = {}
        await self._write_recipes(recipes)
        await rm.add_method(idx, "PrepareRecipe", self._m_prepare,
                            [_arg("Recipe", _S, "model name")], [_arg("Selected", _S, "")])
        # OPC 40100-1: results; LastResult holds the newest identification or cycle
        resm = await root.add_object(idx, "ResultManagement")
        last = await resm.add_object(idx, "LastResult")
        await root.add_reference(last.nodeid, ua.ObjectIds.Organizes)
        empty = CellResult("", "", "", time="")
        for fname, vtype, get in _RESULT_FIELDS:
            await var(last, fname, get(empty), vtype, f"last.{fname}")
        # 40100-1's DiagnosticLevel (UInt16; 0: the basic level, the only one here); the
        # link states and the last refusal are Gripsight's own diagnostics
        await var(root, "DiagnosticLevel", 0, ua.VariantType.UInt16, "diag.level")
        diag = await root.add_object(idx, "Diagnostics")
        for k in ("camera", "robot", "gripper"):
            await var(diag, f"{k.capitalize()}State", links[k], _S, f"link.{k}")
            n[f"root.link.{k}"] = await root.add_variable(
                idx, f"{k.capitalize()}State", ua.Variant(links[k], _S))
        await var(diag, "Sessions", 0, _U, "sessions")
        await var(diag, "LastRefusal", "", _S, "refusal")
        counters_obj = await root.add_object(idx, "Counters")
        for k in _COUNTERS:
            await var(counters_obj, k, counters.get(k, 0), _U, f"count.{k}")
        # Gripsight's own: the commands a line controller sends
        m = root.add_method
        await m(idx, "Identify", self._m_identify, [_arg("Model", _S, "model name ('' = "
                "SelectedRecipe)")], [
            _arg("Found", _B, ""), _arg("CentreX", _D, "px"), _arg("CentreY", _D, "px"),
            _arg("AngleDeg", _D, "deg"), _arg("Inliers", _U, ""),
            _arg("ColourScore", _D, "0-255"), _arg("Candidates", _U, "accepted instances")])
        xyz = [_arg(a, _D, f"{a}, base frame mm") for a in ("X", "Y", "Z")]
        await m(idx, "Measure", self._m_measure, [_arg("Model", _S, "model name")], [
            *xyz, *[_arg(f"Sigma{a}", _D, "1-sigma mm") for a in "XYZ"],
            _arg("Result", _S, "success/failed/stopped"), _arg("FailedStep", _S, "")])
        pick_out = [_arg("Result", _S, "success/failed/stopped"), _arg("FailedStep", _S, ""),
                    *xyz, _arg("CycleTimeS", _D, "s")]
        await m(idx, "Pick", self._m_pick, [_arg("Model", _S, "model name"),
                                             *[_arg(f"Place{a}", _D, f"place {a}, base mm")
                                               for a in "XYZ"]], pick_out)
        await m(idx, "PickAll", self._m_pick_all, [_arg("Model", _S, "model name")], pick_out)
        await m(idx, "Stop", self._m_stop, [], [])
        await m(idx, "Reset", self._m_reset, [], [_arg("State", _S, "state after Reset")])
        # the result event, after 40100-1's ResultReadyEventType
        etype = await server.create_custom_event_type(
            idx, "ResultReadyEventType", ua.ObjectIds.BaseEventType,
            [(f, vt) for f, vt, _ in _RESULT_FIELDS])
        self._event = await server.get_event_generator(etype, root)

    async def _write_recipes(self, recipes: list[dict]) -> None:
        idx, folder = self._idx, self._recipe_folder
        for name in [k for k in self._recipe_nodes if k not in {r["name"] for r in recipes}]:
            await self._server_delete(self._recipe_nodes.pop(name))
        for r in recipes:
            if r["name"] in self._recipe_nodes:
                continue
            obj = await folder.add_object(idx, r["name"])
            for key, vtype in (("min_inliers", _U), ("min_colour_score", _D), ("ratio", _D),
                               ("grip_force_n", _D)):
                label = "".join(w.capitalize() for w in key.split("_"))
                await obj.add_variable(idx, label, ua.Variant(r[key], vtype))
            self._recipe_nodes[r["name"]] = obj
        await self._nodes["recipes"].write_value(ua.Variant([r["name"] for r in recipes], _S))

    async def _server_delete(self, node) -> None:
        await node.delete(recursive=True)

    async def _watch_sessions(self) -> None:
        iserver = self._server.iserver
        while True:
            sessions = getattr(iserver, "_external_sessions", {}).values()
            now = []
            for s in sessions:
                if getattr(getattr(s, "state", None), "name", "") != "Activated":
                    continue
                user = getattr(getattr(s, "user", None), "name", None) or "anonymous"
                peer = s.name if isinstance(s.name, str) else ":".join(str(p) for p in s.name[:2])
                now.append(f"{user}@{peer}")
            now.sort()
            if now != self._clients:
                self._clients = now
                await self._nodes["sessions"].write_value(ua.Variant(len(now), _U))
                self.clients_changed.emit(list(now))
            await asyncio.sleep(0.3)

    # --- methods (server thread) --------------------------------------------------------
    async def _ask(self, fn):
        fut: Future = Future()
        self._hand_over.job.emit((fn, fut, CALLER.get() or "anonymous"))
        return await asyncio.wrap_future(fut)

    async def _answer(self, fn, convert):
        try:
            return convert(await self._ask(fn))
        except Refused as exc:
            await self._nodes["refusal"].write_value(ua.Variant(exc.reason, _S))
            return ua.StatusCode(getattr(ua.StatusCodes, exc.code,
                                         ua.StatusCodes.BadInternalError))

    @staticmethod
    def _values(args) -> list:
        return [a.Value if isinstance(a, ua.Variant) else a for a in args]

    def _bad_args(self, args, n: int):
        if len(args) != n:
            return ua.StatusCode(ua.StatusCodes.BadArgumentsMissing if len(args) < n
                                 else ua.StatusCodes.BadTooManyArguments)
        return None

    async def _m_prepare(self, parent, *args):
        if (bad := self._bad_args(args, 1)) is not None:
            return bad
        (name,) = self._values(args)

        def done(v):
            asyncio.get_running_loop().create_task(
                self._nodes["selected"].write_value(ua.Variant(v, _S)))
            return [ua.Variant(v, _S)]
        return await self._answer(lambda f, w: self.control.select_recipe(name, f, who=w), done)

    async def _m_identify(self, parent, *args):
        if (bad := self._bad_args(args, 1)) is not None:
            return bad
        (name,) = self._values(args)

        def out(r: CellResult):
            return [ua.Variant(r.result == "found", _B), ua.Variant(r.centre_px[0], _D),
                    ua.Variant(r.centre_px[1], _D), ua.Variant(r.angle_deg, _D),
                    ua.Variant(r.inliers, _U), ua.Variant(r.colour_score, _D),
                    ua.Variant(r.candidates, _U)]
        return await self._answer(lambda f, w: self.control.identify(name, f, who=w), out)

    async def _m_measure(self, parent, *args):
        if (bad := self._bad_args(args, 1)) is not None:
            return bad
        (name,) = self._values(args)

        def out(r: CellResult):
            return [*(ua.Variant(v, _D) for v in (r.x, r.y, r.z, *r.sigma)),
                    ua.Variant(r.result, _S), ua.Variant(r.step, _S)]
        return await self._answer(lambda f, w: self.control.measure(name, f, who=w), out)

    @staticmethod
    def _pick_out(r: CellResult):
        return [ua.Variant(r.result, _S), ua.Variant(r.step, _S),
                *(ua.Variant(v, _D) for v in (r.x, r.y, r.z, r.cycle_time_s))]

    async def _m_pick(self, parent, *args):
        if (bad := self._bad_args(args, 4)) is not None:
            return bad
        name, *place = self._values(args)
        return await self._answer(lambda f, w: self.control.pick(name, place, f, who=w),
                                  self._pick_out)

    async def _m_pick_all(self, parent, *args):
        if (bad := self._bad_args(args, 1)) is not None:
            return bad
        (name,) = self._values(args)
        return await self._answer(lambda f, w: self.control.pick_all(name, f, who=w),
                                  self._pick_out)

    async def _m_stop(self, parent, *args):
        return await self._answer(lambda f, w: self.control.stop(f, who=w), lambda _r: [])

    async def _m_reset(self, parent, *args):
        return await self._answer(lambda f, w: self.control.reset(f, who=w),
                                  lambda st: [ua.Variant(st, _S)])

    # --- Qt thread -> server thread -----------------------------------------------------
    def _post(self, coro_fn, *args) -> None:
        loop = self._loop
        if loop is None or loop.is_closed() or not self._ready.is_set() or self._error:
            return
        try:
            fut = asyncio.run_coroutine_threadsafe(coro_fn(*args), loop)
        except RuntimeError:  # the loop closed between the check and the call
            return
        fut.add_done_callback(self._posted)

    def _posted(self, fut) -> None:
        if not fut.cancelled() and fut.exception() is not None:
            exc = fut.exception()
            _log.error("OPC UA address space update failed: %s: %s", type(exc).__name__, exc)
            self.log.emit("error", f"opcua: address space update failed: "
                          f"{type(exc).__name__}: {exc}")

    def _on_state(self, state: str, sub: str) -> None:
        self._post(self._write, {"State": (state, _S), "sm.state": (state, _S),
                                 "AutomaticModeState": (sub, _S),
                                 "sm.sub": (sub, _S)})

    def _on_links(self, links: dict) -> None:
        vals = {}
        for k, v in links.items():
            vals[f"link.{k}"] = vals[f"root.link.{k}"] = (v, _S)
        self._post(self._write, vals)

    def _on_counters(self, counters: dict) -> None:
        self._post(self._write, {f"count.{k}": (int(counters[k]), _U) for k in _COUNTERS})

    def _on_recipes(self, recipes: list) -> None:
        self._post(self._write_recipes, recipes)

    def _on_result(self, r: CellResult) -> None:
        self._post(self._publish_result, r)

    async def _write(self, values: dict) -> None:
        for key, (v, vt) in values.items():
            await self._nodes[key].write_value(ua.Variant(v, vt))

    async def _publish_result(self, r: CellResult) -> None:
        values = {f"last.{f}": (get(r), vt) for f, vt, get in _RESULT_FIELDS}
        await self._write(values)
        ev = self._event.event
        for f, _vt, get in _RESULT_FIELDS:
            setattr(ev, f, get(r))
        ev.Severity = 100 if r.result in ("found", "success") else 500
        where = "" if math.isnan(r.x) else f" at ({r.x:.1f}, {r.y:.1f}, {r.z:.1f}) mm"
        await self._event.trigger(time_attr=_dt.datetime.now(_dt.UTC),
                                  message=f"{r.kind} {r.model}: {r.result}{where}")

"""``gripsight serve --sim`` driven by a real asyncua client over loopback: browse,
Identify, Measure, Pick (the simulator's truth shows the clip at the place), the result
event and LastResult; refusals with their status codes and nothing moving; SIGTERM
during a pick stops the robot and exits 0."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from asyncua import Client, ua

from services.run_log import RunLog
from tests.cell.conftest import CLIENT_KW, cell_node, run, wait_operational

MODEL = "yellow_clip"
PLACE = (420.0, 230.0, 0.0)


def _clip(sim) -> dict:
    return next(o for o in sim.truth()["objects"] if o["name"] == MODEL)


def test_a_line_controller_identifies_measures_and_picks(served):
    sim = served.sim
    assert MODEL in served.ready["models"]
    events: list = []
    changes: list = []

    class Handler:
        def event_notification(self, ev):
            events.append(ev)

        def datachange_notification(self, node, val, data):
            changes.append(val)

    async def go():
        async with Client(served.endpoint, **CLIENT_KW) as c:
            idx, root = await cell_node(c)
            await wait_operational(root, idx)
            names = {(await ch.read_browse_name()).Name for ch in await root.get_children()}
            assert {"Identify", "Measure", "Pick", "PickAll", "Stop", "Reset", "State",
                    "VisionStateMachine", "RecipeManagement", "ResultManagement",
                    "Diagnostics", "Counters", "RobotState"} <= names
            recipes = await (await root.get_child(
                [f"{idx}:RecipeManagement", f"{idx}:Recipes"])).read_value()
            assert MODEL in recipes
            etype = await c.nodes.root.get_child(["0:Types", "0:EventTypes", "0:BaseEventType",
                                                  f"{idx}:ResultReadyEventType"])
            sub = await c.create_subscription(50, Handler())
            await sub.subscribe_events(root, etype)
            last_kind = await root.get_child([f"{idx}:ResultManagement", f"{idx}:LastResult",
                                              f"{idx}:Kind"])
            await sub.subscribe_data_change(last_kind)

            found, cx, cy, angle, inliers, colour, n = await root.call_method(
                f"{idx}:Identify", MODEL)
            assert found and n >= 1 and inliers >= 12 and colour > 120
            assert 0 <= cx < 640 and 0 <= cy < 480 and math.isfinite(angle)

            x, y, z, sx, sy, sz, result, step = await root.call_method(f"{idx}:Measure", MODEL)
            assert result == "success" and step == ""
            truth = _clip(sim)
            assert math.hypot(x - truth["x"], y - truth["y"]) < 5.0
            assert all(0 < s < 10 for s in (sx, sy, sz))

            result, step, *_xyz, cycle_s = await root.call_method(
                f"{idx}:Pick", MODEL, *PLACE)
            assert result == "success" and step == "" and cycle_s > 0
            await asyncio.sleep(0.5)
            picks = await (await root.get_child([f"{idx}:Counters", f"{idx}:Picks"])).read_value()
            model = await (await root.get_child([f"{idx}:ResultManagement", f"{idx}:LastResult",
                                                 f"{idx}:Model"])).read_value()
            return picks, model, await last_kind.read_value()

    picks, model, kind = run(go())
    clip = _clip(sim)
    assert not clip["held"] and math.hypot(clip["x"] - PLACE[0], clip["y"] - PLACE[1]) < 5.0
    assert picks == 1 and model == MODEL and kind == "pick"
    assert [e.Kind for e in events] == ["identify", "measure", "pick"]
    assert events[-1].Result == "success" and events[-1].Model == MODEL
    assert changes[-1] == "pick" and "measure" in changes   # LastResult changed each time


def _pose(sim):
    t = sim.truth()
    return t["flange"], t["moving"], t["gripper"]


def test_bad_calls_are_refused_nothing_moves_and_sigterm_stops_the_pick(served):
    sim = served.sim
    sim.control("home")
    sim.control("scene", seed=5)
    before = _pose(sim)

    async def expect(root, code, *args):
        with pytest.raises(ua.UaStatusCodeError) as err:
            await root.call_method(*args)
        assert type(err.value).__name__ == code, err.value

    async def go():
        async with Client(served.endpoint, **CLIENT_KW) as a, \
                Client(served.endpoint, **CLIENT_KW) as b:
            idx, root = await cell_node(a)
            _, root_b = await cell_node(b)
            await expect(root, "BadInvalidArgument", f"{idx}:Pick", "no_such_model", *PLACE)
            await expect(root, "BadInvalidArgument", f"{idx}:Pick", MODEL, math.nan, 230.0, 0.0)
            await expect(root, "BadInvalidArgument", f"{idx}:Measure", "no_such_model")
            await expect(root, "BadInvalidArgument", f"{idx}:Identify", "no_such_model")
            refusal = await (await root.get_child([f"{idx}:Diagnostics",
                                                   f"{idx}:LastRefusal"])).read_value()
            assert "no_such_model" in refusal
            assert _pose(sim) == before              # nothing was sent to the robot

            # a session waits for its own Pick to end: watch and stop from the other one
            sub_state = await root_b.get_child(f"{idx}:AutomaticModeState")
            first = asyncio.create_task(root.call_method(f"{idx}:Pick", MODEL, *PLACE))
            t0 = time.monotonic()
            while await sub_state.read_value() != "SingleExecution":
                assert time.monotonic() - t0 < 20 and not first.done()
                await asyncio.sleep(0.05)
            await expect(root_b, "BadInvalidState", f"{idx}:Pick", MODEL, *PLACE)
            await root_b.call_method(f"{idx}:Stop")
            result, step, *_ = await first
            assert result == "stopped" and step
            state = await root_b.get_child(f"{idx}:State")
            assert await state.read_value() == "Halted"
            await expect(root_b, "BadInvalidState", f"{idx}:Pick", MODEL, *PLACE)
            assert await root_b.call_method(f"{idx}:Reset") == "Operational"

            # SIGTERM while a pick runs: the robot is stopped, the service exits 0
            sim.control("home")
            sim.control("scene", seed=5)
            second = asyncio.create_task(root.call_method(f"{idx}:Pick", MODEL, *PLACE))
            t0 = time.monotonic()
            while await sub_state.read_value() != "SingleExecution":
                assert time.monotonic() - t0 < 20
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.3)
            code = await asyncio.get_running_loop().run_in_executor(None, served.terminate)
            try:  # answered "stopped" (or BadInvalidState) before the server closed, or cut
                assert (await second)[0] == "stopped"
            except (TimeoutError, ua.UaStatusCodeError, ua.UaError, ConnectionError):
                pass
            return code

    code = run(go())
    assert code == 0
    log = served.log()
    assert "the running cycle was stopped and the robot told to STOP" in log
    assert "SIGTERM: stopping" in log and log.rstrip().endswith("stopped")
    rows = RunLog(served.log_path.parent / "data" / "runs.sqlite").recent()
    assert [r["result"] for r in rows[:2]] == ["stopped", "stopped"]

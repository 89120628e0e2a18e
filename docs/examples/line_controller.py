"""A line controller that drives several Gripsight cells at once over OPC UA.

Start each cell first, each on its own port, for example three simulated ones::

    gripsight serve --sim --seed 1 --endpoint opc.tcp://127.0.0.1:4841 &
    gripsight serve --sim --seed 2 --endpoint opc.tcp://127.0.0.1:4842 &
    gripsight serve --sim --seed 3 --endpoint opc.tcp://127.0.0.1:4843 &

then (each cell prints a ready line when it serves)::

    python docs/examples/line_controller.py opc.tcp://127.0.0.1:4841 \\
        opc.tcp://127.0.0.1:4842 opc.tcp://127.0.0.1:4843 --model yellow_clip

For each cell, at the same time: wait until its ``State`` is Operational, ``Identify``
the model, ``Pick`` it to the place position, and print what came back, with the
result events the cell sent meanwhile. A Pick answers when the cycle ends, so each
cell gets two sessions: one that waits for its Pick, one that watches (and would send
``Stop``). Ctrl-C sends Stop to every cell. Only asyncua is needed (``pip install
asyncua``); nothing here is Gripsight code.
"""

from __future__ import annotations

import argparse
import asyncio
import time

from asyncua import Client, ua

NS = "urn:gripsight:cell"
#: Pick answers when the cycle ends (about 10-20 s): requests and the client's
#: keep-alive probe must wait that long.
CLIENT = {"timeout": 120, "watchdog_intervall": 120}


async def gripsight(client: Client):
    idx = await client.get_namespace_index(NS)
    return idx, await client.nodes.objects.get_child(f"{idx}:Gripsight")


class Events:
    def __init__(self, name: str) -> None:
        self.name = name

    def event_notification(self, ev) -> None:
        where = f" at ({ev.X:.1f}, {ev.Y:.1f}, {ev.Z:.1f}) mm" if ev.X == ev.X else ""  # not NaN
        print(f"[{self.name}] event: {ev.Kind} {ev.Model}: {ev.Result}{where}", flush=True)


async def drive(url: str, model: str, place: tuple[float, float, float], picks: int,
                args) -> list[dict]:
    name = url.rsplit("/", 1)[-1]
    results = []
    cmd, watch = Client(url, **CLIENT), Client(url, **CLIENT)
    for c in (cmd, watch):
        if args.client_cert:  # a secured cell: SignAndEncrypt with our certificate
            await c.set_security_string(f"{args.policy},SignAndEncrypt,"
                                        f"{args.client_cert},{args.client_key}")
        if args.user:
            c.set_user(args.user)
            c.set_password(args.password)
    async with cmd, watch:
        idx, root = await gripsight(cmd)
        _, wroot = await gripsight(watch)
        etype = await watch.nodes.root.get_child(["0:Types", "0:EventTypes", "0:BaseEventType",
                                                  f"{idx}:ResultReadyEventType"])
        sub = await watch.create_subscription(100, Events(name))
        await sub.subscribe_events(wroot, etype)
        state = await wroot.get_child(f"{idx}:State")
        t0 = time.monotonic()
        while (s := await state.read_value()) != "Operational":
            if time.monotonic() - t0 > 60:
                raise RuntimeError(f"{name}: state {s}, not Operational after 60 s")
            await asyncio.sleep(0.5)
        try:
            for i in range(picks):
                found, cx, cy, angle, inliers, colour, n = await root.call_method(
                    f"{idx}:Identify", model)
                print(f"[{name}] Identify: found={found} centre=({cx:.1f}, {cy:.1f}) px "
                      f"angle={angle:.1f} deg inliers={inliers} colour={colour:.0f} "
                      f"instances={n}", flush=True)
                if not found:
                    break
                t = time.monotonic()
                result, step, x, y, z, cycle_s = await root.call_method(
                    f"{idx}:Pick", model, *place)
                results.append({"cell": name, "pick": i + 1, "result": result, "step": step,
                                "at_mm": (round(x, 1), round(y, 1), round(z, 1)),
                                "call_s": round(time.monotonic() - t, 2)})
                print(f"[{name}] Pick {i + 1}: {result}{' at step ' + step if step else ''}; "
                      f"object was at ({x:.1f}, {y:.1f}, {z:.1f}) mm; cycle {cycle_s:.1f} s",
                      flush=True)
        except ua.UaStatusCodeError as exc:
            print(f"[{name}] refused: {type(exc).__name__} "
                  f"({await (await wroot.get_child([f'{idx}:Diagnostics', f'{idx}:LastRefusal'])).read_value()})",
                  flush=True)
        except asyncio.CancelledError:
            await wroot.call_method(f"{idx}:Stop")
            print(f"[{name}] Stop sent", flush=True)
            raise
    return results


async def main_async(args) -> int:
    tasks = [asyncio.create_task(drive(url, args.model, tuple(args.place), args.picks, args))
             for url in args.endpoints]
    done = await asyncio.gather(*tasks, return_exceptions=True)
    failed = 0
    for url, res in zip(args.endpoints, done, strict=True):
        if isinstance(res, BaseException):
            failed += 1
            print(f"{url}: {type(res).__name__}: {res}")
        else:
            ok = sum(r["result"] == "success" for r in res)
            failed += len(res) - ok
            print(f"{url}: {ok} of {len(res)} picks succeeded")
    return 1 if failed else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("endpoints", nargs="+", help="opc.tcp://HOST:PORT of each cell")
    ap.add_argument("--model", default="yellow_clip")
    ap.add_argument("--place", nargs=3, type=float, default=(420.0, 230.0, 0.0),
                    metavar=("X", "Y", "Z"), help="place position, base frame mm")
    ap.add_argument("--picks", type=int, default=1, help="picks per cell (stops when the "
                    "model is no longer found)")
    ap.add_argument("--user", default=None, help="user name (secured cells)")
    ap.add_argument("--password", default=None)
    ap.add_argument("--client-cert", default=None, help="this client's certificate (DER), "
                    "for a secured cell; its application URI must be the client's")
    ap.add_argument("--client-key", default=None, help="its private key (PEM)")
    ap.add_argument("--policy", default="Basic256Sha256", help="the cell's security policy")
    args = ap.parse_args()
    try:
        return asyncio.run(main_async(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())

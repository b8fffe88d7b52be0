"""Read a robot's frames: one message per control step with its clock, every sensor and
reference (with Jacobians) and every effector, as docs/PROTOCOL.md ("Frames and commands")
describes. With --packed, read the packed form instead (docs/PROTOCOL.md, "Packed frames"):
a layout, then the numbers. Then nudge the head with a command put on its command key.

Run, with a simulator up (`cargo run -- sim dexter`):

    python examples/python/read_frames.py [--connect tcp/127.0.0.1:7447] [--node dexter] [--frames 5] [--packed]

Needs the `eclipse-zenoh` package (tests/python/requirements.txt).
"""

import argparse
import json
import math
import queue
import struct
import sys

import zenoh


def unpack(payload, cache={}):
    """A packed frame as the JSON frame's envelope {"v", "seq", "state"}; the layout is parsed
    only when its bytes differ from the last frame's."""
    if payload[:4] != b"cbF1":
        raise ValueError("not a packed frame")
    seq, n = struct.unpack_from("<QI", payload, 4)
    layout_bytes = payload[16:16 + n]
    if cache.get("bytes") != layout_bytes:
        cache["bytes"], cache["layout"] = layout_bytes, json.loads(layout_bytes)
    layout = cache["layout"]
    body = payload[16 + n:]
    if len(body) % 8:
        raise ValueError("the values are not whole f64s")
    values = struct.unpack(f"<{len(body) // 8}d", body)
    if not all(math.isfinite(v) for v in values):
        raise ValueError("a value is not finite")
    at = 0

    def take(k):
        nonlocal at
        at += k
        if at > len(values):
            raise ValueError("fewer values than the layout says")
        return list(values[at - k:at])

    time = take(1)[0]
    sensors = {}
    for s in layout["sensors"]:
        value = take(s["value"]) if s["value"] is not None else None
        jacobians = [{"effector": j["effector"],
                      "jacobian": {"rows": j["rows"], "cols": j["cols"], "data": take(j["rows"] * j["cols"])}}
                     for j in s["jacobians"]]
        sensors[s["name"]] = {"type": s["type"], "value": value, "time": time, "maps": s["maps"],
                              "jacobians": jacobians}
    effectors = {}
    for e in layout["effectors"]:
        position, target = take(e["position"]), take(e["target"])
        holding, etime = take(2)
        effectors[e["name"]] = {"type": e["type"], "position": position, "ranges": e["ranges"], "target": target,
                                "holding": holding != 0.0, "watchdog": e["watchdog"], "time": etime}
    if at != len(values):
        raise ValueError("more values than the layout says")
    return {"v": 1, "seq": seq, "state": {"time": time, "sensors": sensors, "effectors": effectors}}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--mode", choices=["peer", "client"], default="peer",
                        help="client: through the router at --connect (cb router, or zenohd)")
    parser.add_argument("--node", default="dexter")
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--packed", action="store_true", help="read the packed frames")
    args = parser.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(args.mode))
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        # Find the node's robot by its liveliness token, and ask it where its frames go.
        tokens = [str(r.ok.key_expr) for r in session.liveliness().get(f"cb/@live/{args.node}/robot/*", timeout=5)
                  if r.ok]
        if not tokens:
            sys.exit(f"no robot on node {args.node!r} at {args.connect}")
        robot = "cb/" + tokens[0][len("cb/@live/"):]
        reply = next(iter(session.get(robot, payload=json.dumps({"v": 1, "op": "get"}), timeout=5)))
        info = json.loads(reply.ok.payload.to_bytes())["ok"]
        print(f"{robot}: {len(info['sensors'])} sensors, {len(info['references'])} references, "
              f"effectors {', '.join(info['effectors'])}; frames on {info['frame']}, packed on {info['packed']}")

        frames = queue.Queue()
        if args.packed:
            sub = session.declare_subscriber(info["packed"], lambda s: frames.put(unpack(s.payload.to_bytes())))
        else:
            sub = session.declare_subscriber(info["frame"], lambda s: frames.put(json.loads(s.payload.to_bytes())))
        for _ in range(args.frames):
            frame = frames.get(timeout=5)  # {"v": 1, "seq": n, "state": {...}}
            state = frame["state"]
            joints = state["sensors"].get("head.joints", {}).get("value")
            print(f"frame {frame['seq']}: t = {state['time']:.3f} s, head.joints = {joints}, "
                  f"head holding = {state['effectors']['head']['holding']}")
        sub.undeclare()

        # A command is a put on the effector's command key: no reply; the next frames show it.
        command = {"v": 1, "state": {"command": [0.2, 0.1]}}
        session.put(f"cb/{args.node}/effector/head/@command", json.dumps(command))
        print("put head command [0.2, 0.1]")


if __name__ == "__main__":
    main()

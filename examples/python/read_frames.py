"""Read a robot's frames: one message per control step with its clock, every sensor and
reference (with Jacobians) and every effector, as docs/PROTOCOL.md ("Frames and commands")
describes. Then nudge the head with a command put on its command key.

Run, with a simulator up (`cargo run -- sim dexter`):

    python examples/python/read_frames.py [--connect tcp/127.0.0.1:7447] [--node dexter] [--frames 5]

Needs the `eclipse-zenoh` package (tests/python/requirements.txt).
"""

import argparse
import json
import queue
import sys

import zenoh


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--node", default="dexter")
    parser.add_argument("--frames", type=int, default=5)
    args = parser.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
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
              f"effectors {', '.join(info['effectors'])}; frames on {info['frame']}")

        frames = queue.Queue()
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

"""A controller that knows the bench only by its wire contract (docs/wire_schema.json).

It imports nothing from this repository: only ``zenoh`` and ``struct`` (plus the standard
library's ``zlib`` for the CRC-32 every frame ends with), so it is what a controller in C++, Rust
or MATLAB has to do, written out in Python. It joins the bench's router as the remote
``controller`` node of ``bench up --remote controller`` and flies a hover with a cascaded PD:

    bench router --listen tcp/127.0.0.1:7447 &
    bench up hover_smoke --connect tcp/127.0.0.1:7447 --remote controller --no-recorder &
    python examples/wire_controller.py --connect tcp/127.0.0.1:7447 \\
        --digest "$(bench scenarios --digest hover_smoke)" --hover 0,0,-2

What a controller node does on the bus (docs/bus.md):

1. holds a liveliness token on ``bench/<vehicle>/alive/<node>`` (the plant sees it die);
2. answers ``bench/<vehicle>/ready/<node>`` with a ControlReplyMsg whose text carries
   ``scenario=<digest>`` (``bench up`` flies only with nodes that loaded the same experiment);
3. answers control requests on ``bench/<vehicle>/ctl/<node>`` (STOP ends it);
4. for every StateMsg on ``bench/<vehicle>/state``, puts one TorqueCommandMsg on
   ``bench/<vehicle>/cmd`` naming that state's ``seq`` and ``t_mono_ns`` (the plant takes only
   answers to states it published, newest first); a state the plant re-sends (the same ``seq``
   and ``t_mono_ns``: in lockstep it re-sends every 50 ms while it waits) gets the same bytes
   again, and the law is not stepped twice (a second, different answer would be refused);
5. ends when the plant's EventMsg of kind ``exit`` arrives on ``bench/<vehicle>/event/plant``.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import threading
import time
import zlib

import zenoh

# --- the frame (docs/wire_schema.json "frame") ----------------------------------------------
HEADER = struct.Struct(
    "<2sBBBBHQqQ"
)  # magic, type, version, flags, reserved, body_len, seq, t_sim_us, t_mono_ns
CRC = struct.Struct("<I")
MAGIC = b"MB"
# --- the bodies this controller reads and writes (docs/wire_schema.json "messages") ------------
STATE = (
    1,
    2,
    struct.Struct("<3d3d3d3dBB"),
)  # StateMsg v2: position, velocity, euler, rates, fresh_xy, fresh_z
TORQUE = (
    2,
    2,
    struct.Struct("<QQQBd3d"),
)  # TorqueCommandMsg v2: tick, state_seq, state_t_mono_ns, armed, thrust, torque
EVENT = (6, 1, struct.Struct("<HHH"))  # EventMsg v1: kind, message, exit_reason (lengths; UTF-8 follows)
REQUEST = (8, 1, struct.Struct("<BH"))  # ControlRequestMsg v1: verb, requester (length)
REPLY = (9, 1, struct.Struct("<BBHBH"))  # ControlReplyMsg v1: verb, accepted, node, state, message (lengths)
VERB_START, VERB_STOP, VERB_KILL = 3, 4, 5  # ControlVerb
STATE_READY, STATE_RUNNING, STATE_STOPPED = 1, 3, 4  # NodeState

# the vehicle this law believes in (seed Table 1), and its gains
MASS_KG, GRAVITY, INERTIA = 1.80, 9.81, (0.0232, 0.0249, 0.0342)
KP_POS, KD_POS, KP_Z, KD_Z, KP_ATT, KD_ATT, MAX_TILT = 1.2, 1.8, 4.0, 4.0, 64.0, 14.0, 0.5


def frame(kind: tuple[int, int, struct.Struct], body: bytes, seq: int, t_sim_us: int) -> bytes:
    """Header + body + CRC-32 of both."""
    msg_type, version, _ = kind
    head = HEADER.pack(MAGIC, msg_type, version, 0, 0, len(body), seq, t_sim_us, time.monotonic_ns())
    return head + body + CRC.pack(zlib.crc32(head + body))


def unframe(data: bytes, kind: tuple[int, int, struct.Struct]) -> tuple[int, int, int, bytes] | None:
    """(seq, t_sim_us, t_mono_ns, body) of a frame of ``kind``, or None if it is not one (checked
    as the schema says: magic, type, version, size, CRC)."""
    if len(data) < HEADER.size + CRC.size:
        return None
    magic, msg_type, version, _flags, _res, body_len, seq, t_sim_us, t_mono_ns = HEADER.unpack_from(data)
    if (magic, msg_type, version) != (MAGIC, kind[0], kind[1]) or len(
        data
    ) != HEADER.size + body_len + CRC.size:
        return None
    if CRC.unpack_from(data, len(data) - CRC.size)[0] != zlib.crc32(data[: -CRC.size]):
        return None
    return seq, t_sim_us, t_mono_ns, data[HEADER.size : -CRC.size]


def texts(body: bytes, fixed: struct.Struct, lengths: list[int]) -> list[str]:
    """The UTF-8 strings after a fixed body, in field order."""
    out, off = [], fixed.size
    for n in lengths:
        out.append(body[off : off + n].decode("utf-8"))
        off += n
    return out


def reply(verb: int, accepted: bool, node: str, state: int, message: str) -> bytes:
    n, m = node.encode(), message.encode()
    return frame(REPLY, REPLY[2].pack(verb, accepted, len(n), state, len(m)) + n + m, 0, 0)


class PdLaw:
    """Cascaded PD to a fixed hover point (NED, z down; thrust along body -z)."""

    def __init__(self, hover: tuple[float, float, float]) -> None:
        self.hover = hover
        self.last: tuple[float, ...] | None = None
        self.vel = [0.0, 0.0, 0.0]

    def step(self, dt: float, pos: tuple[float, ...], euler: tuple[float, ...], rates: tuple[float, ...]):
        if self.last is not None:
            a = dt / (0.08 + dt)
            self.vel = [v + a * ((p - q) / dt - v) for v, p, q in zip(self.vel, pos, self.last, strict=True)]
        self.last = pos
        kp, kd = (KP_POS, KP_POS, KP_Z), (KD_POS, KD_POS, KD_Z)
        acc = [kp[i] * (self.hover[i] - pos[i]) - kd[i] * self.vel[i] for i in range(3)]
        lift = max(GRAVITY - acc[2], 0.2 * GRAVITY)
        phi_sp = max(-MAX_TILT, min(MAX_TILT, acc[1] / lift))  # yaw held at 0
        theta_sp = max(-MAX_TILT, min(MAX_TILT, -acc[0] / lift))
        thrust = MASS_KG * lift / (math.cos(euler[0]) * math.cos(euler[1]))
        err = (phi_sp - euler[0], theta_sp - euler[1], -euler[2])
        kpa, kda = (KP_ATT, KP_ATT, 16.0), (KD_ATT, KD_ATT, 8.0)
        torque = tuple(INERTIA[i] * (kpa[i] * err[i] - kda[i] * rates[i]) for i in range(3))
        return thrust, torque


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", required=True, help="the bench router's endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--digest", required=True, help="`bench scenarios --digest SCENARIO [--set ...]`")
    ap.add_argument("--hover", default="0,0,-2", help="hover point x,y,z [m] NED")
    ap.add_argument("--rate-hz", type=float, default=500.0, help="the scenario's rates.controller_hz")
    ap.add_argument("--vehicle", default="uav1")
    ap.add_argument("--node", default="controller")
    ap.add_argument("--wait-s", type=float, default=30.0, help="how long to wait for the router")
    args = ap.parse_args(argv)
    hover = tuple(float(v) for v in args.hover.split(","))
    law, dt = PdLaw(hover), 1.0 / args.rate_hz  # type: ignore[arg-type]  # a 3-tuple by construction
    base = f"bench/{args.vehicle}"
    conf = zenoh.Config()  # a client of the bench's router, no multicast scouting
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{args.connect}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    done = threading.Event()
    state = [STATE_READY]
    counts = {"states": 0, "commands": 0, "refused": 0, "repeats": 0}
    last: list[tuple[int, int, bytes]] = []  # (seq, t_mono_ns, answer) of the last state answered

    session = None
    t_end = time.monotonic() + args.wait_s
    while session is None:  # the router may still be starting
        try:
            session = zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > t_end:
                print(
                    f"[wire_controller] no router at {args.connect} within {args.wait_s} s", file=sys.stderr
                )
                return 1
            time.sleep(0.2)
    with session:
        cmd = session.declare_publisher(f"{base}/cmd", express=True)

        def on_state(sample: zenoh.Sample) -> None:
            got = unframe(sample.payload.to_bytes(), STATE)
            if got is None:
                counts["refused"] += 1
                return
            seq, t_sim_us, t_mono_ns, body = got
            if last and last[0][:2] == (seq, t_mono_ns):  # the plant re-sent it (our answer was slow):
                counts["repeats"] += 1  # the same answer again, the law not stepped twice
                cmd.put(last[0][2])
                return
            f = STATE[2].unpack_from(body)
            counts["states"] += 1
            thrust, torque = law.step(dt, f[0:3], f[6:9], f[9:12])
            body_out = TORQUE[2].pack(seq, seq, t_mono_ns, True, thrust, *torque)
            answer = frame(TORQUE, body_out, counts["commands"], t_sim_us)
            cmd.put(answer)
            last[:] = [(seq, t_mono_ns, answer)]
            counts["commands"] += 1

        def on_event(sample: zenoh.Sample) -> None:
            got = unframe(sample.payload.to_bytes(), EVENT)
            if got is not None:
                body = got[3]
                kind = texts(body, EVENT[2], list(EVENT[2].unpack_from(body)))[0]
                if kind == "exit":
                    done.set()

        def on_ready(query: zenoh.Query) -> None:
            with query:
                query.reply(
                    query.key_expr, reply(VERB_START, True, args.node, state[0], f"scenario={args.digest}")
                )

        def on_ctl(query: zenoh.Query) -> None:
            with query:
                got = unframe(query.payload.to_bytes() if query.payload is not None else b"", REQUEST)
                verb = REQUEST[2].unpack_from(got[3])[0] if got is not None else 0
                if verb in (VERB_STOP, VERB_KILL):
                    state[0] = STATE_STOPPED
                    done.set()
                elif verb == VERB_START:
                    state[0] = STATE_RUNNING
                query.reply(
                    query.key_expr, reply(verb or VERB_STOP, got is not None, args.node, state[0], "")
                )

        token = session.liveliness().declare_token(f"{base}/alive/{args.node}")
        subs = [
            session.declare_subscriber(f"{base}/state", on_state),
            session.declare_subscriber(f"{base}/event/plant", on_event),
            session.declare_queryable(f"{base}/ready/{args.node}", on_ready),
            session.declare_queryable(f"{base}/ctl/{args.node}", on_ctl),
        ]
        print(f"[wire_controller] serving {base} as '{args.node}'", flush=True)
        done.wait()
        time.sleep(0.2)  # the last command's put leaves before the session closes
        for s in subs:
            s.undeclare()
        token.undeclare()
    print(f"[wire_controller] done: {counts}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

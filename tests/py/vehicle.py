"""A minimal ArduPilot-Copter-like vehicle written with pymavlink, MAVLink's
reference implementation, for AeroCharge's interoperability test.

It listens on udpin:127.0.0.1:0, prints the bound port on the first line of
stdout, answers the bridge's handshake as ArduPilot does (SET_MESSAGE_INTERVAL,
DO_SET_MODE GUIDED, arming refused once by "pre-arm checks", NAV_TAKEOFF only
when armed in GUIDED, RTL), streams LOCAL_POSITION_NED at the requested rate,
and records every HEARTBEAT, SET_POSITION_TARGET_LOCAL_NED, NAMED_VALUE_FLOAT
and COMMAND_LONG it decodes, with all their fields, into a JSON file.

usage: vehicle.py OUT.json TIME_SCALE
"""

import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

out_path, scale = sys.argv[1], float(sys.argv[2])
conn = mavutil.mavlink_connection(
    "udpin:127.0.0.1:0", source_system=1, source_component=1, dialect="ardupilotmega"
)
print(conn.port.getsockname()[1], flush=True)
mav = conn.mav
M = mavutil.mavlink

GUIDED, RTL = 4, 6
state = {"mode": 0, "armed": False, "n": 0.0, "e": 0.0, "alt": 0.0, "alt_target": 0.0}
record = {"heartbeats": [], "setpoints": [], "named": [], "commands": []}
interval = {}  # message id -> period, simulated s
last_sent = {}
arm_attempts = 0
t_start = time.time()


def sim_now():
    return (time.time() - t_start) * scale


def fields(msg):
    # NaN ("use the current value" in COMMAND_LONG) is not JSON: spell it
    d = {k: ("NaN" if isinstance(v, float) and v != v else v) for k, v in msg.to_dict().items()}
    d["_srcSystem"] = msg.get_srcSystem()
    d["_srcComponent"] = msg.get_srcComponent()
    d["_v2"] = msg.get_msgbuf()[0] == 0xFD
    return d


def ack(cmd, result):
    mav.command_ack_send(cmd, result)


def heartbeat():
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if state["mode"] == GUIDED:
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    if state["armed"]:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    mav.heartbeat_send(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, state["mode"], M.MAV_STATE_ACTIVE
    )


done_at = None
last_hb = -1.0
last_step = sim_now()
deadline = time.time() + 60
while time.time() < deadline:
    now = sim_now()
    if now - last_hb >= 1.0:
        heartbeat()
        last_hb = now
    # altitude: 5 m/s up, 3 m/s down
    dt = now - last_step
    last_step = now
    err = state["alt_target"] - state["alt"]
    state["alt"] += max(-3.0 * dt, min(5.0 * dt, err))
    for mid, period in interval.items():
        if now - last_sent.get(mid, -1e9) >= period:
            last_sent[mid] = now
            if mid == 32:
                mav.local_position_ned_send(
                    int(now * 1000), state["n"], state["e"], -state["alt"], 0.0, 0.0, 0.0
                )
            elif mid == 33:
                mav.global_position_int_send(
                    int(now * 1000), -353632620, 1491652370, 584000 + int(state["alt"] * 1000),
                    int(state["alt"] * 1000), 0, 0, 0, 65535,
                )
    if done_at is not None and state["alt"] <= 0.0:
        state["armed"] = False
        heartbeat()
        if now - done_at > 3.0:
            break
    msg = conn.recv_match(blocking=False)
    if msg is None:
        time.sleep(0.001)
        continue
    kind = msg.get_type()
    if kind == "HEARTBEAT":
        record["heartbeats"].append(fields(msg))
    elif kind == "SET_POSITION_TARGET_LOCAL_NED":
        record["setpoints"].append(fields(msg))
        if state["mode"] == GUIDED and state["armed"] and state["alt"] > 0.2:
            state["n"], state["e"] = msg.x, msg.y
    elif kind == "NAMED_VALUE_FLOAT":
        record["named"].append(fields(msg))
    elif kind == "COMMAND_LONG":
        record["commands"].append(fields(msg))
        c = msg.command
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            interval[int(msg.param1)] = msg.param2 * 1e-6
            ack(c, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_DO_SET_MODE:
            if int(msg.param1) & 1:
                state["mode"] = int(msg.param2)
                ack(c, M.MAV_RESULT_ACCEPTED)
            else:
                ack(c, M.MAV_RESULT_DENIED)
        elif c == M.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 == 1.0:
            arm_attempts += 1
            if arm_attempts == 1:
                ack(c, M.MAV_RESULT_FAILED)  # "PreArm: EKF not ready"
            else:
                state["armed"] = True
                ack(c, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_NAV_TAKEOFF:
            if state["armed"] and state["mode"] == GUIDED and state["alt"] < 0.2:
                state["alt_target"] = msg.param7
                ack(c, M.MAV_RESULT_ACCEPTED)
            else:
                ack(c, M.MAV_RESULT_FAILED)
        elif c == M.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == 242:
            # HOME_POSITION before the ACK, as ArduPilot does: home at the
            # local origin
            mav.home_position_send(
                -353632620, 1491652300, 584000, 0.0, 0.0, 0.0,
                [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            )
            ack(c, M.MAV_RESULT_ACCEPTED)
        elif c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            state["mode"] = RTL
            state["n"], state["e"], state["alt_target"] = 0.0, 0.0, 0.0
            done_at = now
            ack(c, M.MAV_RESULT_ACCEPTED)
        else:
            ack(c, M.MAV_RESULT_UNSUPPORTED)

with open(out_path, "w") as f:
    json.dump(record, f)
sys.exit(0 if done_at is not None else 1)

"""A stand-in for the ArduPlane SITL binary, for the bench's SITL path when the real one is absent.

    python tests/support/fake_arduplane.py --model plane --speedup 1 -I N --home LAT,LON,ALT,HDG
        --defaults @ROMFS/models/plane.parm,FILE

It takes the arguments hil/bench/sitl.py gives the real binary, reads SYSID_THISMAV from the
defaults FILE, connects to the bench's ``--serial0 tcpclient:HOST:PORT`` (else listens on TCP
5760 + 10 N as SITL's SERIAL0 does; with ``--serial0 udpclient:HOST:PORT`` SERIAL0 is that UDP
peer, the radio, and the bench's side channel is ``--serial1``, or TCP 5762 + 10 N), and speaks ArduPlane's side
of the bring-up and of GUIDED: HEARTBEAT (custom mode, armed flag), GPS_RAW_INT,
EKF_STATUS_REPORT, SYS_STATUS (pre-arm bit), GLOBAL_POSITION_INT and SIM_STATE at the rates
asked with SET_MESSAGE_INTERVAL (else 1 Hz / 4 Hz); DO_SET_MODE, COMPONENT_ARM_DISARM,
DO_REPOSITION, DO_CHANGE_SPEED and SET_ATTITUDE_TARGET (roll flown as a coordinated turn) are
acknowledged and flown by a point-mass plane. The GPS and EKF report ready after 1 s, the
climb is 20 m/s, so a bring-up takes seconds. It is no model of ArduPlane's dynamics.

On the radio (SERIAL0 as a UDP client), as ArduPlane 4.7 does: HEARTBEAT at 1 Hz, and
SERVO_OUTPUT_RAW at 4 Hz (its default RC_CHAN stream) until PARAM_SET MAV1_RC_CHAN 0 (echoed
with PARAM_VALUE; the 4.6 name SR0_RC_CHAN is ignored, as 4.7 ignores it); REQUEST_MESSAGE
answered with the message and a COMMAND_ACK on the channel it came on; SET_MESSAGE_INTERVAL
applied to that channel, its interval counted from receipt (-1 off, 0 default); COMMAND_INT
GUIDED_CHANGE_HEADING (course over ground) held by a bank of 50 deg per rad of course error.
"""

from __future__ import annotations

import argparse
import math
import socket
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

R_EARTH = 6_378_137.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model")
    ap.add_argument("--speedup")
    ap.add_argument("-I", type=int, default=0)
    ap.add_argument("--home")
    ap.add_argument("--defaults")
    ap.add_argument("--serial0")
    ap.add_argument("--serial1")
    ap.add_argument("--serial2")
    argv = sys.argv[1:]
    for k in range(len(argv) - 1):  # getopt takes "--home -35.3,..." as the real binary does
        if argv[k] == "--home":
            argv[k : k + 2] = [f"--home={argv[k + 1]}", ""]
    a = ap.parse_args([x for x in argv if x])
    params = {}
    for path in a.defaults.split(","):
        if path.startswith("@ROMFS/"):
            continue
        for line in open(path):
            k, _, v = line.partition(" ")
            if k:
                params[k] = float(v)
    sysid = int(params.get("MAV_SYSID", params.get("SYSID_THISMAV", 1)))
    tkoff = params.get("TKOFF_ALT", 50.0)
    lat0, lon0, alt0, hdg = (float(x) for x in a.home.split(","))
    radio = None  # SERIAL0 to link-emu: a UDP client
    if a.serial0 is not None and a.serial0.startswith("udpclient:"):
        host, port = a.serial0.removeprefix("udpclient:").rsplit(":", 1)
        radio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        radio.connect((host, int(port)))
        radio.setblocking(False)
    link = a.serial0 if radio is None else a.serial1  # the station's, or the side channel
    if link is not None and link.startswith("tcpclient:"):  # as the bench starts it
        host, port = link.removeprefix("tcpclient:").rsplit(":", 1)
        conn = socket.create_connection((host, int(port)))
    else:  # SITL's default: a TCP listener (on loopback here; the real binary's binds every interface)
        srv = socket.socket()
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", 5760 + 10 * a.I + (2 if radio is not None else 0)))
        srv.listen(1)
        print("Waiting for connection ....", flush=True)
        conn, _ = srv.accept()
    conn.setblocking(False)
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.robust_parsing = True
    north = east = 0.0
    up = 0.0
    psi = math.radians(hdg)
    phi = 0.0
    speed = 0.0
    air_cmd = 20.0
    mode, armed = 0, False
    hold = None
    intervals = {33: 0.25, 108: 0.25}
    last_sent = {}
    radio_intervals = {0: 1.0, 36: 0.25}  # HEARTBEAT, SERVO_OUTPUT_RAW (until MAV1_RC_CHAN 0)
    radio_sent: dict = {}
    params["MAV1_RC_CHAN"] = 4.0
    roll_cmd, roll_t = 0.0, -1e9
    course_cmd, accel_cmd = None, 9.8
    t0 = time.monotonic()
    last = t0

    def send(m, on_radio=False):
        try:
            if on_radio:
                radio.send(m.pack(mav))
            else:
                conn.sendall(m.pack(mav))
        except OSError:
            pass

    def ack(cmd, result=mavlink.MAV_RESULT_ACCEPTED, on_radio=False):
        send(mav.command_ack_encode(cmd, result), on_radio)

    def position(t):
        lat = lat0 + math.degrees(north / R_EARTH)
        lon = lon0 + math.degrees(east / (R_EARTH * math.cos(math.radians(lat0))))
        vn, ve = speed * math.cos(psi), speed * math.sin(psi)
        return mav.global_position_int_encode(
            int(t * 1000),
            round(lat * 1e7),
            round(lon * 1e7),
            round((alt0 + up) * 1000),
            round(up * 1000),
            round(vn * 100),
            round(ve * 100),
            0,
            round(math.degrees(psi) % 360 * 100),
        )

    while True:
        now = time.monotonic()
        dt, last = now - last, now
        t = now - t0
        try:
            data = conn.recv(65536)
            if not data:
                return 0
        except BlockingIOError:
            data = b""
        except OSError:
            return 0
        inbox = [(m, False) for m in mav.parse_buffer(data) or []]
        if radio is not None:
            while True:
                try:
                    datagram = radio.recv(65536)
                except OSError:
                    break
                inbox += [(m, True) for m in mav.parse_buffer(datagram) or []]
        for m, on_radio in inbox:
            kind = m.get_type()
            if kind == "PARAM_SET" and m.target_system == sysid:
                name = m.param_id.rstrip("\x00")
                if name in params or name.startswith("MAV1_"):  # 4.7's names; SR0_* unknown
                    params[name] = m.param_value
                    if name == "MAV1_RC_CHAN":
                        radio_intervals[36] = 0.0 if m.param_value == 0 else 1.0 / m.param_value
                    echo = mav.param_value_encode(m.param_id.encode(), m.param_value, m.param_type, 900, 0)
                    send(echo)
                    if radio is not None:
                        send(echo, True)
            elif kind == "COMMAND_LONG" and m.target_system == sysid and m.command == 512:
                if int(m.param1) == 33:  # REQUEST_MESSAGE: the message, then the ACK
                    send(position(t), on_radio)
                    ack(512, on_radio=on_radio)
                else:
                    ack(512, mavlink.MAV_RESULT_UNSUPPORTED, on_radio)
            elif kind == "COMMAND_INT" and m.target_system == sysid and m.command == 43002:
                if mode == 15 and 0.0 <= m.param2 < 360.0:
                    course_cmd, accel_cmd = math.radians(m.param2), max(m.param3, 0.05)
                    ack(43002, on_radio=on_radio)
                else:
                    ack(
                        43002,
                        mavlink.MAV_RESULT_DENIED if mode == 15 else mavlink.MAV_RESULT_FAILED,
                        on_radio,
                    )
            elif kind == "COMMAND_LONG" and m.target_system == sysid:
                c = m.command
                if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:  # on the channel it came on, as ArduPilot
                    table, sent = (radio_intervals, radio_sent) if on_radio else (intervals, last_sent)
                    table[int(m.param1)] = (
                        0.0 if m.param2 == -1 else (1.0 if m.param2 == 0 else m.param2 / 1e6)
                    )
                    sent[int(m.param1)] = t  # the interval is counted from the command's receipt
                    ack(c, on_radio=on_radio)
                elif c == mavlink.MAV_CMD_DO_SET_MODE:
                    mode = int(m.param2)
                    ack(c)
                elif c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    armed = m.param1 == 1.0
                    ack(c)
                elif c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                    air_cmd = m.param2
                    ack(c, on_radio=on_radio)
                else:
                    ack(c, mavlink.MAV_RESULT_UNSUPPORTED, on_radio)
            elif (
                kind == "COMMAND_INT"
                and m.target_system == sysid
                and m.command == mavlink.MAV_CMD_DO_REPOSITION
            ):
                hold = (m.x * 1e-7, m.y * 1e-7, m.z)
                mode = 15
                ack(m.command)
            elif kind == "SET_ATTITUDE_TARGET" and m.target_system == sysid and mode == 15:
                q = m.q
                roll_cmd = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
                roll_t = t
        # the point-mass plane
        if armed and mode in (13, 15, 12):
            speed += max(-2 * dt, min(2 * dt, air_cmd - speed))
            if mode == 13:
                up = min(tkoff, up + 20.0 * dt)
                target_phi = 0.0
            elif mode == 15 and t - roll_t < 3.0:
                target_phi = max(-0.8, min(0.8, roll_cmd))
            elif mode == 15 and course_cmd is not None:  # GUIDED's course hold (GUIDED_P 50 deg/rad)
                err = (course_cmd - psi + math.pi) % (2 * math.pi) - math.pi
                lim = math.atan(accel_cmd / 9.80665)
                target_phi = max(-lim, min(lim, math.radians(50.0) * err))
            elif hold is not None:  # loiter-ish: fly towards the hold point
                hn = math.radians(hold[0] - lat0) * R_EARTH
                he = math.radians(hold[1] - lon0) * R_EARTH * math.cos(math.radians(lat0))
                up += max(-5 * dt, min(5 * dt, hold[2] - alt0 - up))
                want = math.atan2(he - east, hn - north)
                err = (want - psi + math.pi) % (2 * math.pi) - math.pi
                target_phi = max(-0.5, min(0.5, 1.0 * err))
            else:
                target_phi = 0.0
            phi += max(-1.0 * dt, min(1.0 * dt, target_phi - phi))
            if speed > 1.0:
                psi += 9.80665 * math.tan(phi) / speed * dt
            north += speed * math.cos(psi) * dt
            east += speed * math.sin(psi) * dt
        lat = lat0 + math.degrees(north / R_EARTH)
        lon = lon0 + math.degrees(east / (R_EARTH * math.cos(math.radians(lat0))))
        ready = t > 1.0
        vn, ve = speed * math.cos(psi), speed * math.sin(psi)

        def due(mid, default, t=t):
            period = intervals.get(mid, default)
            if period <= 0 or t - last_sent.get(mid, -1e9) < period:
                return False
            last_sent[mid] = t
            return True

        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        )
        if mode == 15:  # ArduPlane's base_mode in GUIDED (GCS_MAVLINK_Plane::base_mode)
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        heartbeat = mav.heartbeat_encode(
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, 4
        )
        if due(0, 1.0):
            send(heartbeat)
        if radio is not None:
            for mid, period in radio_intervals.items():
                if period > 0 and t - radio_sent.get(mid, -1e9) >= period:
                    # ArduPilot's regular clock: the next is due a period after the last was due
                    due_s = radio_sent.get(mid, -1e9) + period
                    radio_sent[mid] = due_s if t - due_s < period else t
                    if mid == 0:
                        send(heartbeat, True)
                    else:
                        send(mav.servo_output_raw_encode(int(t * 1e6), 0, *([1500] * 8)), True)
        if due(24, 1.0):
            send(mav.gps_raw_int_encode(int(t * 1e6), 3 if ready else 1, 0, 0, 0, 0, 0, 0, 0, 10))
        if due(193, 1.0):
            flags = 0b111111 if ready else mavlink.EKF_UNINITIALIZED
            send(mav.ekf_status_report_encode(flags, 0, 0, 0, 0, 0))
        if due(1, 1.0):
            bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            send(mav.sys_status_encode(bit, bit, bit if ready else 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        if due(33, 0.25):
            send(position(t))
        if due(108, 0.25):
            send(
                mav.sim_state_encode(
                    1, 0, 0, 0, phi, 0, psi, 0, 0, 0, 0, 0, 0,
                    lat * 1e7, lon * 1e7, alt0 + up, 0, 0, vn, ve, 0,
                    round(lat * 1e7), round(lon * 1e7),
                )
            )  # fmt: skip
        time.sleep(0.005)


if __name__ == "__main__":
    sys.exit(main())

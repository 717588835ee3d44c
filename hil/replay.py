"""A finished run folder played back through the live view's page (``gcs replay RUN_DIR --web``).

Sans-IO: :class:`RunRecord` is what a run folder holds, read once; :class:`Replay` turns it
into the live view's messages (``gcs/web/message.py``: one ``hello``, then ``update`` messages
of the same schema) at any speed, with seek and pause, given the wall time by its caller. The
runner (``hil/cli/replay.py``) owns the clock, the signals and the server.

What a run folder holds (``hil/summary.py``, ``gcs/realtime_station.py``):

- ``summary.json``: the fleet's name, its file (``source``) and seed, the runner, the alarms
  (``link.ground.alarms``), the formation's epoch and, in real time, the speed-up;
- ``telemetry.tlog``: every frame the station received and sent, stamped (``gcs/tlog.py``);
- ``timeseries.npz``: a lockstep run's record, per vehicle loop step (a bench run has none).

The fleet file named in the summary (or ``--fleet``) gives what the page draws the formation
with (the schedule, each pattern's ``T`` and ``R`` of Eq. 7, the origin, the safety distance),
read as the run read it.

The replay's updates are the run's guidance updates, on the fleet's guidance-rate grid from the
formation's start to the run's last frame. At each:

- with a time series (a lockstep run): each vehicle's position over ground and about the
  moving centre, its radius error (rho - rho_d, Eq. 7), shape error (``gcs/shape.py``), the
  commanded U and psi, the centre and the phase are the run's own records at that time;
- without one (a real-time run): the positions are the station's received GLOBAL_POSITION_INT
  reports (``link/wire/position.py``), dead-reckoned from their arrival with their velocity;
  the centre is the schedule's (Eqs. 1-2's moving frame, ``gcs/formation.py``), the radius and
  shape errors are computed from them as the station computes them, the commands are the
  ground's SET_ATTITUDE_TARGET (psi from its quaternion, U from its thrust, ``link/wire/``);
- in both: the mode is the vehicle's latest HEARTBEAT, the report age the time since its
  latest report, the link state the station's own table (``gcs/link_state.py``) driven by the
  same events, the alarms the summary's up to that time, and ``mavlink[]`` the messages the
  station received since the previous update sent (at most :data:`MAVLINK_PER_UPDATE`).

A replay-only ``replay`` object rides on both messages (the run's span, the replay time, its
speed, paused, and ``cut``: the update does not follow the previous one, so the page drops its
trails); everything else is the live schema (``docs/guide/web-view.md``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcs.tlog import LOCKSTEP_EPOCH_S, read_tlog
from link.validate import ParamError

TLOG = "telemetry.tlog"
SUMMARY = "summary.json"
TIMESERIES = "timeseries.npz"
MAVLINK_PER_UPDATE = 256  # received messages carried by one replayed update, the newest kept
MAX_PAGE_RATE_HZ = 50.0  # updates sent per wall second, at most (as the live view, hil/web_view.py)
HOLD_REPEAT_S = 0.5  # while paused, the frame in view is sent again this often (a page that opens then)
ALARMS_KEEP = 10  # the latest alarm lines on an update (as the live station's ALARM_LINES_KEEP)
SPEED_RANGE = (0.01, 1000.0)  # replay seconds per wall second


class ReplayError(ParamError):
    """A run folder that cannot be replayed: the one line to print."""


# -- the run folder ------------------------------------------------------------------------------
@dataclass
class RunRecord:
    """What a run folder holds, decoded once (see the module docstring)."""

    path: Path
    summary: dict
    fleet: object  # hil.fleet.FleetConfig
    station: object  # gcs.config.StationConfig
    times_s: np.ndarray  # (K,) the replay's updates, station time
    t_form_s: np.ndarray  # (K,)
    phase: np.ndarray  # (K,) int
    centre: np.ndarray  # (K, 3)
    ned: np.ndarray  # (K, n, 3) over ground
    rel: np.ndarray  # (K, n, 3) about the centre
    rho_err: np.ndarray  # (K, n)
    shape_err: np.ndarray  # (K, n)
    U: np.ndarray  # (K, n), NaN unknown
    psi_deg: np.ndarray  # (K, n), NaN unknown
    age: np.ndarray  # (K, n), NaN before a first report
    link: np.ndarray  # (K, n) index into LINK_NAMES
    mode: list  # (K) of n-tuples of mode names or None
    min_sep: np.ndarray  # (K,) the least separation so far
    rx_frames: list  # (station time, frame) the station received, in time order
    rx_upto: np.ndarray  # (K,) rx_frames[:rx_upto[k]] arrived at or before update k
    alarms: list  # (t_s, who, kind, text), in time order
    source_kind: str  # "timeseries" or "tlog"

    @property
    def start_s(self) -> float:
        return float(self.times_s[0])

    @property
    def end_s(self) -> float:
        return float(self.times_s[-1])

    def __len__(self) -> int:
        return int(self.times_s.size)


def load_run(run_dir: str | Path, fleet_file: str | Path | None = None) -> RunRecord:
    """Read ``run_dir`` (raises :class:`ReplayError` with one line when it cannot be played,
    ``hil.fleet.FleetError`` when its fleet file is bad)."""
    path = Path(run_dir)
    if not path.exists():
        raise ReplayError(f"{path}: no such folder")
    if not path.is_dir():
        raise ReplayError(f"{path}: not a folder (a run folder holds {SUMMARY} and {TLOG})")
    if not (path / TLOG).is_file():
        raise ReplayError(
            f"{path}: no {TLOG} (a run over a MAVLink or radio link writes one; "
            f'[link] mode = "direct" writes none)'
        )
    try:
        summary = json.loads((path / SUMMARY).read_text())
    except FileNotFoundError:
        raise ReplayError(f"{path}: no {SUMMARY} (the run did not finish)") from None
    except (OSError, ValueError) as exc:
        raise ReplayError(f"{path / SUMMARY}: unreadable ({exc})") from None
    try:
        records = read_tlog((path / TLOG).read_bytes())
    except ValueError as exc:
        raise ReplayError(f"{path / TLOG}: {exc}") from None
    if not records:
        raise ReplayError(f"{path / TLOG}: holds no frame")
    fleet = _fleet_of(path, summary, fleet_file)
    from hil.compose import station_config

    station = station_config(fleet)
    if [v.name for v in station.vehicles] != list(summary.get("vehicles", [])):
        raise ReplayError(
            f"{path}: the run's vehicles {summary.get('vehicles')} are not the fleet file's "
            f"{[v.name for v in station.vehicles]} ({station.source}; pass --fleet)"
        )
    ts = None
    if (path / TIMESERIES).is_file():
        with np.load(path / TIMESERIES) as z:
            ts = {k: z[k] for k in z.files}
    return _build(path, summary, fleet, station, records, ts)


def _fleet_of(path: Path, summary: dict, fleet_file):
    from hil.fleet import load_fleet

    seed = summary.get("seed")
    if fleet_file is not None:
        return load_fleet(fleet_file, seed=seed)
    source = str(summary.get("source", ""))
    if source.startswith("<embedded"):
        return load_fleet(None, seed=seed)
    for candidate in (Path(source), path / Path(source).name):
        if source and candidate.is_file():
            return load_fleet(candidate, seed=seed)
    raise ReplayError(f"{path}: the run's fleet file {source!r} is not there; pass --fleet FILE")


def _station_time(summary: dict, stamps: np.ndarray, setpoint_pairs: list) -> np.ndarray:
    """Station seconds of the tlog's Unix stamps: the lockstep run's are from its fixed epoch;
    a real-time run's are wall seconds (station seconds / speed-up) from an epoch the folder
    does not name, found from the ground's setpoints, whose ``time_boot_ms`` is station time."""
    if summary.get("runner") == "lockstep":
        return stamps - LOCKSTEP_EPOCH_S
    speedup = float(summary.get("speedup", 1.0) or 1.0)
    if setpoint_pairs:
        offsets = [stamp - boot_s / speedup for stamp, boot_s in setpoint_pairs]
        wall0 = float(np.median(offsets))
    else:  # no setpoint (onboard guidance): the last frame at the run's end
        wall0 = float(stamps[-1]) - float(summary.get("station_s", 0.0)) / speedup
    return (stamps - wall0) * speedup


def _build(path, summary, fleet, station, records, ts) -> RunRecord:
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    from gcs.formation import FormationGuidance
    from gcs.ground_params import GroundParams
    from gcs.link_state import LinkEvent, LinkState, LinkStateMachine
    from gcs.potential.pattern import pattern_rho
    from gcs.shape import shape_error, shape_targets
    from link.wire.heartbeat import decode_heartbeat
    from link.wire.setpoint import Setpoint
    from link.wire.units import geodetic_to_ned, thrust_to_airspeed

    n = len(station.vehicles)
    index_of = {int(v.sysid): i for i, v in enumerate(station.vehicles)}
    profiles = [v.command_profile for v in station.vehicles]
    mav = dialect.MAVLink(None)
    mav.robust_parsing = True
    decoded = []  # (stamp, frame, msg)
    for stamp, frame in records:
        try:
            msgs = mav.parse_buffer(frame) or []
        except Exception:  # noqa: BLE001 - a frame pymavlink refuses is skipped, as the station does
            continue
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                decoded.append((stamp, frame, m))
    if not decoded:
        raise ReplayError(f"{path / TLOG}: no MAVLink message in it")
    stamps = np.array([d[0] for d in decoded])
    pairs = [
        (d[0], d[2].time_boot_ms / 1000.0)
        for d in decoded
        if d[2].get_type() == "SET_ATTITUDE_TARGET" and d[2].get_srcSystem() not in index_of
    ]
    station_t = _station_time(summary, stamps, pairs)

    ground = summary.get("link", {}).get("ground", {}) or {}
    epoch = summary.get("formation_epoch_s", ground.get("formation_epoch_s"))
    epoch = 0.0 if epoch is None else float(epoch)
    t_end = float(station_t[-1])
    if ts is not None and ts["t_s"].size:
        t_end = min(t_end, float(ts["t_s"][-1]) + epoch)
    period = 1.0 / float(station.guidance_rate_hz)
    start = max(epoch, 0.0)
    if t_end <= start:
        raise ReplayError(
            f"{path}: the run ended ({t_end:.2f} s) before its formation started ({start:.2f} s)"
        )
    times = start + period * np.arange(int(math.floor((t_end - start) / period + 1e-9)) + 1)
    K = times.size
    t_form = times - epoch

    # one pass over the frames, in time order, sampling the state at each update
    order = np.argsort(station_t, kind="stable")
    stale_after = GroundParams.for_link(station.link).stale_after_s
    machines = [LinkStateMachine(0.0) for _ in range(n)]
    last_rx = [None] * n
    report = [None] * n  # (rx time, lat, lon, alt, vel)
    mode = [None] * n
    cmd_U = [math.nan] * n
    cmd_psi = [math.nan] * n
    rx_frames: list = []
    rx_upto = np.zeros(K, dtype=np.int64)
    age = np.full((K, n), np.nan)
    link = np.zeros((K, n), dtype=np.int8)
    modes: list = []
    U = np.full((K, n), np.nan)
    psi = np.full((K, n), np.nan)
    rep_at = [[None] * n for _ in range(K)]
    names = LINK_NAMES
    state_ix = {s: names.index(s.name) for s in LinkState}
    j = 0
    m_count = len(order)
    for k in range(K):
        tk = times[k]
        while j < m_count and station_t[order[j]] <= tk + 1e-9:
            t = float(station_t[order[j]])
            _stamp, frame, msg = decoded[order[j]]
            j += 1
            src = msg.get_srcSystem()
            kind = msg.get_type()
            i = index_of.get(src)
            if i is not None:  # received from a vehicle
                rx_frames.append((t, frame))
                lk = machines[i]
                if lk.state is LinkState.LIVE and last_rx[i] is not None and t - last_rx[i] > stale_after:
                    lk.fire(LinkEvent.TIMEOUT, t)
                if kind == "GLOBAL_POSITION_INT":
                    last_rx[i] = t
                    report[i] = (t, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, (msg.vx, msg.vy, msg.vz))
                    lk.fire(LinkEvent.POSITION, t)
                elif kind == "HEARTBEAT" and msg.type != dialect.MAV_TYPE_GCS:
                    status = decode_heartbeat(msg)
                    mode[i] = status.mode_name
                    if status.failsafe:
                        ev = LinkEvent.HEARTBEAT_FAILSAFE
                    elif last_rx[i] is None:
                        ev = LinkEvent.HEARTBEAT_UNREPORTED
                    else:
                        ev = LinkEvent.HEARTBEAT
                    if (lk.state, ev) in _LEGAL:
                        lk.fire(ev, t)
                    if lk.state is LinkState.LIVE and t - last_rx[i] > stale_after:
                        lk.fire(LinkEvent.TIMEOUT, t)
            elif kind == "SET_ATTITUDE_TARGET":
                i = index_of.get(int(msg.target_system))
                targets = range(n) if msg.target_system == 0 else ([] if i is None else [i])
                sp = Setpoint.from_msg(msg)
                try:
                    _phi, _theta, p = sp.euler_rad()
                except ValueError:
                    continue
                for ii in targets:
                    cmd_psi[ii] = math.degrees(p)
                    if profiles[ii] == "paper" and sp.uses_thrust:
                        cmd_U[ii] = thrust_to_airspeed(sp.commanded_thrust())
            elif kind == "COMMAND_LONG" and int(msg.command) == dialect.MAV_CMD_DO_CHANGE_SPEED:
                i = index_of.get(int(msg.target_system))
                if i is not None and profiles[i] != "paper" and msg.param2 > 0:
                    cmd_U[i] = float(msg.param2)
        for i in range(n):
            lk = machines[i]
            if lk.state is LinkState.LIVE and last_rx[i] is not None and tk - last_rx[i] > stale_after:
                lk.fire(LinkEvent.TIMEOUT, tk)
            link[k, i] = state_ix[lk.state]
            if last_rx[i] is not None:
                age[k, i] = tk - last_rx[i]
            rep_at[k][i] = report[i]
        modes.append(tuple(mode))
        U[k] = cmd_U
        psi[k] = cmd_psi
        rx_upto[k] = len(rx_frames)

    guidance = FormationGuidance(station)
    phase = np.array([station.phase_index_at(float(t)) for t in t_form], dtype=np.int64)
    centre = np.array([guidance.centre_at(float(t), int(p)) for t, p in zip(t_form, phase)])
    targets = shape_targets([v.offset_m for v in station.vehicles], station.phases)
    if ts is not None:
        src = np.clip(np.searchsorted(ts["t_s"], t_form + 1e-9, side="right") - 1, 0, ts["t_s"].size - 1)
        ned = ts["pos_ned_m"][src]
        rel = ts["pos_form_m"][src]
        centre = ts["centre_ned_m"][src]
        phase = ts["phase_index"][src].astype(np.int64)
        rho_err = ts["radius_error_m"][src]
        shape = ts["shape_error_m"][src]
        U = ts["cmd_U_mps"][src]
        psi = np.degrees(ts["cmd_psi_rad"][src])
        kind_of_source = "timeseries"
    else:
        # every report converted in one call (pymap3d takes arrays), then dead-reckoned
        origin = station.origin_lla
        uniq = {id(r): r for row in rep_at for r in row if r is not None}
        keys = list(uniq)
        if keys:
            lat = np.array([uniq[q][1] for q in keys])
            lon = np.array([uniq[q][2] for q in keys])
            alt = np.array([uniq[q][3] for q in keys])
            n_, e_, d_ = _ned_arrays(lat, lon, alt, origin, geodetic_to_ned)
            ned_of = {q: np.array([n_[x], e_[x], d_[x]]) for x, q in enumerate(keys)}
        ned = np.full((K, n, 3), np.nan)
        for k in range(K):
            for i, r in enumerate(rep_at[k]):
                if r is not None:
                    vel = np.asarray(r[4], dtype=float) * 0.01
                    ned[k, i] = ned_of[id(r)] + vel * (times[k] - r[0])
        rel = ned - centre[:, None, :]
        rho_err = np.full((K, n), np.nan)
        shape = np.full((K, n), np.nan)
        for k in range(K):
            ok = np.isfinite(rel[k]).all(axis=1)
            if not ok.any():
                continue
            pat = station.phases[int(phase[k])].pattern
            rho_err[k, ok] = pattern_rho(rel[k, ok], pat) - pat.rho_d
            if ok.all():
                shape[k] = shape_error(rel[k], pat, targets[int(phase[k])])
        kind_of_source = "tlog"
    min_sep = _running_min_separation(ned)
    alarms = sorted((tuple(a) for a in ground.get("alarms", []) or []), key=lambda a: float(a[0]))
    return RunRecord(
        path=path,
        summary=summary,
        fleet=fleet,
        station=station,
        times_s=times,
        t_form_s=t_form,
        phase=phase,
        centre=np.asarray(centre, dtype=float),
        ned=np.asarray(ned, dtype=float),
        rel=np.asarray(rel, dtype=float),
        rho_err=np.asarray(rho_err, dtype=float),
        shape_err=np.asarray(shape, dtype=float),
        U=np.asarray(U, dtype=float),
        psi_deg=np.asarray(psi, dtype=float),
        age=age,
        link=link,
        mode=modes,
        min_sep=min_sep,
        rx_frames=rx_frames,
        rx_upto=rx_upto,
        alarms=alarms,
        source_kind=kind_of_source,
    )


LINK_NAMES = ("UNKNOWN", "LIVE", "STALE", "FAILSAFE")


def _legal_pairs():
    from gcs.link_state import TRANSITIONS

    return frozenset(TRANSITIONS)


_LEGAL = _legal_pairs()


def _ned_arrays(lat, lon, alt, origin, scalar):
    import pymap3d

    try:
        return pymap3d.geodetic2ned(lat, lon, alt, *origin)
    except TypeError:  # a pymap3d without array support: one at a time, as the station does
        out = np.array([scalar(a, b, c, origin) for a, b, c in zip(lat, lon, alt)])
        return out[:, 0], out[:, 1], out[:, 2]


def _running_min_separation(ned: np.ndarray) -> np.ndarray:
    """(K,) the least distance between two vehicles up to each update (NaN until a pair is known)."""
    K, n = ned.shape[:2]
    if n < 2:
        return np.full(K, np.nan)
    iu, ju = np.triu_indices(n, 1)
    pair = np.linalg.norm(ned[:, iu, :] - ned[:, ju, :], axis=-1)  # (K, pairs), NaN if unknown
    least = np.where(np.isfinite(pair), pair, np.inf).min(axis=1)
    so_far = np.minimum.accumulate(least)
    return np.where(np.isfinite(so_far), so_far, np.nan)


# -- the messages --------------------------------------------------------------------------------
def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _vec(a) -> list | None:
    a = [float(x) for x in a]
    return a if all(math.isfinite(x) for x in a) else None


def hello_of(run: RunRecord, speed: float) -> dict:
    """The live ``hello`` of the run's fleet, with the replay's span."""
    from gcs.web.message import hello_message

    msg = hello_message(run.station, duration_s=max(run.station.duration_s, float(run.t_form_s[-1])))
    msg["replay"] = {
        "run": str(run.path),
        "runner": run.summary.get("runner"),
        "source": run.source_kind,
        "start_s": run.start_s,
        "end_s": run.end_s,
        "updates": len(run),
        "speed": float(speed),
    }
    return msg


def update_of(run: RunRecord, k: int, seq: int, wall_s: float, since: int | None, replay: dict) -> dict:
    """The live ``update`` message of the run's update ``k``; ``mavlink`` holds the received
    messages after update ``since`` (None: after update k - 1), at most MAVLINK_PER_UPDATE."""
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    st = run.station
    ft = float(run.t_form_s[k])
    ph = int(run.phase[k])
    nxt = next((p for p in st.phases if p.start_s > ft + 1e-9), None)
    vehicles = []
    for i, v in enumerate(st.vehicles):
        ned = _vec(run.ned[k, i])
        vehicles.append(
            {
                "name": v.name,
                "sysid": int(v.sysid),
                "rel_ned_m": _vec(run.rel[k, i]),
                "ned_m": ned,
                "rho_err_m": _num(run.rho_err[k, i]),
                "shape_err_m": _num(run.shape_err[k, i]),
                "U_mps": _num(run.U[k, i]),
                "psi_deg": _num(run.psi_deg[k, i]),
                "link": LINK_NAMES[int(run.link[k, i])],
                "mode": run.mode[k][i],
                "age_s": _num(run.age[k, i]),
                "setpoint_latency_s": None,
            }
        )
    lo = int(run.rx_upto[k - 1]) if k > 0 else 0
    if since is not None and since < k:
        lo = int(run.rx_upto[since]) if since >= 0 else 0
    hi = int(run.rx_upto[k])
    lo = max(lo, hi - MAVLINK_PER_UPDATE)
    mav = dialect.MAVLink(None)
    mav.robust_parsing = True
    messages = []
    for _t, frame in run.rx_frames[lo:hi]:
        try:
            messages += [m for m in mav.parse_buffer(frame) or [] if m.get_type() != "BAD_DATA"]
        except Exception:  # noqa: BLE001 - decoded once at load; never expected here
            continue
    t_station = float(run.times_s[k])
    alarms = [a for a in run.alarms if float(a[0]) <= t_station + 1e-9][-ALARMS_KEEP:]
    return {
        "type": "update",
        "seq": seq,
        "wall_s": wall_s,
        "station_s": t_station,
        "t_form_s": ft,
        "phase": ph,
        "rho_d": float(st.phases[ph].pattern.rho_d),
        "next_change": None
        if nxt is None
        else {"at_s": float(nxt.start_s), "rho_d": float(nxt.pattern.rho_d), "in_s": float(nxt.start_s - ft)},
        "centre_ned_m": [float(x) for x in run.centre[k]],
        "vehicles": vehicles,
        "link": {"channel_utilisation": None, "collisions": None, "min_separation_m": _num(run.min_sep[k])},
        "alarms": [
            {"t_s": float(a[0]), "who": str(a[1]), "kind": str(a[2]), "text": str(a[3])} for a in alarms
        ],
        "mavlink": messages,
        "replay": replay,
    }


# -- the replay's clock and controls ---------------------------------------------------------------
@dataclass
class Replay:
    """The replay of ``run``: which update is due at a wall time, seek, pause and speed.

    Replay time runs at ``speed`` run seconds per wall second from an anchor (the wall time and
    replay time of the last play, seek or speed change). :meth:`poll` returns the messages to
    send now: the newest update at or before the replay time when it is a new one, at most
    MAX_PAGE_RATE_HZ a wall second; while paused, the update in view every HOLD_REPEAT_S.
    At the end the replay pauses there (``finished``)."""

    run: RunRecord
    speed: float = 1.0
    wall0: float = 0.0
    paused: bool = False
    k: int = -1  # the last update sent
    seq: int = 0
    finished: bool = False
    _anchor_wall: float = field(default=0.0, repr=False)
    _anchor_t: float = field(default=0.0, repr=False)
    _last_sent_wall: float = field(default=-math.inf, repr=False)
    _cut: bool = field(default=True, repr=False)

    def __post_init__(self) -> None:
        self.speed = _check_speed(self.speed)
        self._anchor_wall = self.wall0
        self._anchor_t = self.run.start_s

    # -- time ------------------------------------------------------------------------------------
    def time_s(self, wall: float) -> float:
        """The replay's station time at ``wall``."""
        if self.paused:
            return self._anchor_t
        return min(self.run.end_s, self._anchor_t + self.speed * (wall - self._anchor_wall))

    def index_at(self, t_s: float) -> int:
        """The newest update at or before ``t_s`` (the first one before the run's start)."""
        k = int(np.searchsorted(self.run.times_s, t_s + 1e-9, side="right")) - 1
        return min(max(k, 0), len(self.run) - 1)

    def next_wake(self, wall: float) -> float:
        """The wall time at which :meth:`poll` has something to send, at the latest."""
        if self.paused:
            return self._last_sent_wall + HOLD_REPEAT_S
        nxt = min(self.k + 1, len(self.run) - 1)
        due = self._anchor_wall + (float(self.run.times_s[nxt]) - self._anchor_t) / self.speed
        return max(due, self._last_sent_wall + 0.75 / MAX_PAGE_RATE_HZ, wall)

    # -- controls (from the page, or the command line) --------------------------------------------
    def seek(self, t_s: float, wall: float) -> None:
        t = min(max(float(t_s), self.run.start_s), self.run.end_s)
        self._anchor_t, self._anchor_wall = t, wall
        self.finished = False
        self._cut = True
        self._last_sent_wall = -math.inf  # show it at once, paused or not

    def pause(self, wall: float) -> None:
        if not self.paused:
            self._anchor_t, self._anchor_wall = self.time_s(wall), wall
            self.paused = True

    def play(self, wall: float) -> None:
        if self.paused:
            if self._anchor_t >= self.run.end_s:  # played to the end: from the start again
                self.seek(self.run.start_s, wall)
            self._anchor_wall = wall
            self.paused = False
            self.finished = False

    def set_speed(self, speed: float, wall: float) -> None:
        self._anchor_t, self._anchor_wall = self.time_s(wall), wall
        self.speed = _check_speed(speed)

    def control(self, msg: dict, wall: float) -> bool:
        """A control message from a page: ``{"type": "seek", "t_s": T}``, ``{"type": "pause"}``,
        ``{"type": "play"}``, ``{"type": "speed", "speed": X}``; False if not one of them."""
        try:
            kind = msg.get("type")
            if kind == "seek":
                self.seek(float(msg["t_s"]), wall)
            elif kind == "pause":
                self.pause(wall)
            elif kind == "play":
                self.play(wall)
            elif kind == "speed":
                self.set_speed(float(msg["speed"]), wall)
            else:
                return False
        except (KeyError, TypeError, ValueError, AttributeError):
            return False
        return True

    # -- the messages ------------------------------------------------------------------------------
    def poll(self, wall: float, wall_unix: float | None = None) -> list[dict]:
        """The update to send at ``wall`` (a list of zero or one message)."""
        if wall - self._last_sent_wall < 0.75 / MAX_PAGE_RATE_HZ - 1e-9:
            return []
        t = self.time_s(wall)
        k = self.index_at(t)
        repeat = k == self.k and not self._cut
        if repeat and not (self.paused and wall - self._last_sent_wall >= HOLD_REPEAT_S - 1e-9):
            return []
        if not self.paused and t >= self.run.end_s and k == len(self.run) - 1:
            self.pause(wall)
            self.finished = True
        since = None if self._cut else self.k
        if repeat:
            since = k  # the messages were sent with it the first time
        self.seq += 1
        msg = update_of(
            self.run,
            k,
            self.seq,
            wall if wall_unix is None else wall_unix,
            since,
            {"t_s": float(self.run.times_s[k]), "speed": self.speed, "paused": self.paused, "cut": self._cut},
        )
        if repeat:
            msg["mavlink"] = []
        self.k, self._cut, self._last_sent_wall = k, False, wall
        return [msg]


def _check_speed(speed: float) -> float:
    speed = float(speed)
    lo, hi = SPEED_RANGE
    if not (math.isfinite(speed) and lo <= speed <= hi):
        raise ValueError(f"speed {speed!r} is not within {lo:g}..{hi:g}")
    return speed

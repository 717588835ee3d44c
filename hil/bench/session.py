"""One bench run: ``gcs --fleet F`` in real time, with the vehicles and the radio it starts.

The order (``plan.py`` says what is spawned):

1. the station's own listening socket (UDP without the radio), so the vehicles have somewhere
   to send;
2. ``link-emu`` (radio fleets): its endpoint line gives the ground's and each vehicle's end;
3. ``firmware-model --fleet F --start-on-stdin --truth URL``: one process for every spawned
   vehicle. It compiles (a warm-up tick) before it prints its endpoint lines, so the first real
   tick is on time, not late by the compile (the cold start);
4. the station's ports; then one epoch for everybody: ``start T`` on firmware-model's stdin,
   and the station's time 0 at the same ``time.monotonic()`` T. The vehicles' clock is then the
   station's (offset 0, as in lockstep), which the slotted schedule needs: the ground's burst
   at k P, vehicle i's report in its slot (``hil.compose.report_schedule``).
5. the run: ``RealtimeStation`` flies until the fleet's duration (formation time) or
   ``--duration``; the truth side channel feeds the separation monitor (bound to its first
   valid sender, ``truth_monitor.py``); link-emu's periodic statistics feed the screen and
   say how many datagrams of foreign senders its ports dropped; every alarm is counted and
   its lines are rate-limited (``alarms.py``); the station's older per-update rows go to the
   summary's running figures (``hil.summary.StationView``); a child that dies ends the run.
6. the end, however it comes (a signal, a dead child, an exception): every child is stopped
   (``children.py``), ``summary.json`` is written in the lockstep schema with the truth and
   the radio's statistics and the alarms by kind (an ``ATTACKED`` line when foreign traffic
   was refused), and the exit code says what happened (``hil.exit_codes.ExitCode``); with ``--check``
   what the run did not fly (a vehicle never heard, no guidance update, a phase not reached)
   fails as a check of its own (``hil.summary.flight_failures``).

A vehicle with a URL is connected as given (a real airframe): the clocks are then not shared,
and the station estimates each offset as it does without the bench.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

from gcs.safety import safety_distance
from hil.bench.alarms import AlarmLog
from hil.bench.children import ChildError, Children
from hil.bench.plan import plan as make_plan
from hil.bench.plan import station_url
from hil.bench.reports import collect, drain_radio_stats, read_truth
from hil.bench.results import attach_views, bench_facts, bench_summary, copy_air_log, final_note
from hil.bench.screen import BenchScreen
from hil.bench.spawn import BenchError, ports_with, radio_peers, start_radio, start_vehicles
from hil.bench.truth_monitor import TIME_SLACK_S, SeparationMonitor, owned_by
from hil.bench.view import bench_view
from hil.exit_codes import ExitCode

__all__ = ["BenchError", "BenchSession", "fleet_path"]

START_LEAD_S = 0.3  # wall seconds between the start line and time 0: the children read it first


class _Notes:
    """A text stream whose lines go to the screen as event notes (for RealtimeStation)."""

    def __init__(self, screen: BenchScreen) -> None:
        self.screen, self.buf = screen, ""

    def write(self, text: str) -> int:
        self.buf += text
        while "\n" in self.buf:
            line, self.buf = self.buf.split("\n", 1)
            if line:
                self.screen.note(line)
        return len(text)

    def flush(self) -> None:
        pass


def fleet_path(config) -> str:
    """The fleet file to hand the children (the embedded default has no path of its own)."""
    src = Path(str(config.source))
    if src.is_file():
        return str(src.resolve())
    import hil

    return str(Path(hil.__file__).parent / "fleets" / "paper-ideal.toml")


class BenchSession:
    """The bench for one fleet file; :meth:`run` returns the exit code."""

    def __init__(
        self,
        config,
        out_dir: Path,
        speedup: float = 1.0,
        transport: str = "udp",
        connect: dict[str, str] | None = None,
        duration_s: float | None = None,
        check: bool = False,
        quiet: bool = False,
        live: bool | None = None,
        stream=sys.stdout,
        fleet_file: str | None = None,
        overrides: list[str] = (),
        signing=None,
        web: str | None = None,
        mirrors: list = (),
        sitl_path: str | None = None,
        takeoff: bool = False,
        rt_priority: int | None = None,
    ) -> None:
        from hil.compose import report_schedule, station_config

        self.config = config
        self.out_dir = Path(out_dir)
        self.speedup = float(speedup)
        self.transport = transport
        self.plan = make_plan(config, connect or {}, transport)
        self.duration_s = duration_s if duration_s is not None else config.duration_s
        self.check = check
        self.quiet = quiet
        self.stream = stream
        self.live = live
        self.fleet_file = fleet_file or fleet_path(config)
        self.overrides = list(overrides)
        self.signing = signing  # the station's link.signing.LinkSigning (the fleet's key), or None
        self.sitl_path = sitl_path  # gcs --sitl (else $ARDUPLANE_SITL), for arduplane-sitl vehicles
        self.takeoff = takeoff  # gcs --takeoff: the bring-up may arm and take off (never by default)
        self.engagement = None  # the SITL fleet's engagement (centre NED, station time), once engaged
        if self.plan.sitl and self.plan.radio and transport != "udp":
            raise BenchError(
                "SITL vehicles through the radio model need --transport udp (their SERIAL0 is a "
                "UDP client of link-emu)"
            )
        self.station_cfg = station_config(config)
        self.schedule = report_schedule(config, radio=self.plan.radio)
        facts = self.station_cfg.facts
        self.safety_m = safety_distance(facts).safety_m  # span + 95 % relative error (gcs/safety.py)
        self.radio_stats: dict | None = None
        self.radio_final: dict | None = None
        self.firmware_summary: dict | None = None
        self.stop_requested = False
        self.station = None
        self.alarms = None  # an AlarmLog once the screen is up (hil/bench/alarms.py)
        self.radio_foreign: dict[str, int] = {}  # link-emu's foreign datagrams per port, so far
        self.dead_child: str | None = None
        self.radio_child = None  # link-emu, for radio fleets
        self.air_log: Path | None = None  # link-emu's --air-log, in the bench's scratch folder
        self.views = (None, None)  # hil.summary.StationView of the station and of the truth
        self.web = web  # --web [HOST:]PORT: the live view (hil/web_view.py), or None
        self.rt_priority = rt_priority  # --rt-priority N: the station's loop under SCHED_FIFO
        self.web_feed = None
        self.mirrors = list(mirrors)  # gcs.mirror.Mirror, open: the station closes them
        # the alarm from the station's own view, for every vehicle the bench does not emulate
        from hil.bench.view_separation import ViewSeparation

        self.view_names = [v.name for v in config.vehicles if v.name not in self.plan.spawned]
        vf = [facts[[v.name for v in config.vehicles].index(n)] for n in self.view_names]
        self.view_separation = ViewSeparation(
            self.view_names,
            self.safety_m,
            [f.gps_relative_m for f in vf],
            [f.accel_max_mps2 + 9.80665 * math.tan(math.radians(f.bank_max_deg)) for f in vf],
        )

    def stop(self) -> None:
        """Stop the run (safe from a signal handler)."""
        self.stop_requested = True
        if self.station is not None:
            self.station.stop()

    # -- starting -------------------------------------------------------------------------------
    def run(self) -> int:
        from gcs.ground_vehicle import vehicle_key
        from gcs.realtime_station import RealtimeParams, RealtimeStation, open_ports
        from hil.summary import flight_failures, write_summary
        from link.transports import open_transport

        cfg = self.config
        names = [v.name for v in cfg.vehicles]
        # each vehicle's key, (network, sysid) as gcs.ground_vehicle.vehicle_key: the sysid on one network
        sysids = [vehicle_key(v.network, v.sysid) for v in cfg.vehicles]
        # the truth: the emulators' side channel, and each SITL's SIM_STATE on its own link
        truthful = list(self.plan.spawned) + list(self.plan.sitl)
        spawned_idx = [names.index(n) for n in truthful]
        self.monitor = monitor = SeparationMonitor(
            [sysids[i] for i in spawned_idx],
            truthful,
            self.safety_m,
            # a station turn up to a wall second late still takes the frames that came meanwhile
            time_slack_s=TIME_SLACK_S + self.speedup,
            vouch=self._truth_vouch,
        )
        self._fm_pid: int | None = None  # firmware-model's process: the one sender of the truth
        ports = []
        truth = None
        listen: dict = {}  # network index -> the station's socket for its spawned vehicles (udp)
        record = None
        code = ExitCode.OK
        with (
            tempfile.TemporaryDirectory(prefix="gcs-bench-") as tmpdir,
            Children() as kids,
            BenchScreen(self.stream, live=self.live) as screen,
        ):
            self.screen = screen
            self.alarms = AlarmLog(screen.note)
            tmp = Path(tmpdir)
            sitl_taps = []  # through the radio: each SITL's side channel, read for SIM_STATE
            try:
                eps = start_radio(self, kids, tmp) if self.plan.radio else {}
                sitl_ports = self._bring_up_sitl(kids, tmp, eps) if self.plan.sitl else []
                truth = open_transport("udpin:127.0.0.1:0")
                truth_url = station_url(truth.endpoint)
                station_urls = dict(self.plan.connected)
                vehicle_urls: dict[str, str] = {}
                if self.plan.radio:
                    for n in self.plan.spawned:
                        station_urls[n] = station_url(eps["gcs"])
                        vehicle_urls[n] = station_url(eps[n])
                    for n in self.plan.sitl:
                        station_urls[n] = station_url(eps["gcs"])
                    sitl_taps = [p.transport for p in sitl_ports]
                    sitl_ports = []
                elif self.transport == "udp":
                    # one socket per MAVLink network (the first's always, as with one network):
                    # its [[network]] listen, else any port
                    nets = {v.name: v.network for v in cfg.vehicles}
                    for k in sorted({0} | {nets[n] for n in self.plan.spawned}):
                        given = self.config.networks[k].listen if self.config.networks else None
                        listen[k] = open_transport(given or "udpin:127.0.0.1:0")
                    for n in self.plan.spawned:
                        vehicle_urls[n] = station_url(listen[nets[n]].endpoint)
                else:
                    for n in self.plan.spawned:
                        vehicle_urls[n] = "pty:"
                fm, printed = None, {}
                if self.plan.spawned:
                    fm, printed = start_vehicles(self, kids, vehicle_urls, truth_url)
                    self._fm_pid = fm.proc.pid
                if not self.plan.radio and self.transport == "pty":
                    for n in self.plan.spawned:
                        station_urls[n] = station_url(printed[n])
                if listen:  # the station's sockets are already open: hand them over
                    ports = ports_with(self.station_cfg, station_urls, listen)
                else:
                    ports = open_ports(self.station_cfg, station_urls)
                ports += sitl_ports
                all_spawned = not self.plan.connected and not self.plan.sitl
                params = RealtimeParams(
                    speedup=self.speedup,
                    duration_s=self.duration_s,
                    status_every_s=0.0,
                    clock_offset_s=0.0 if all_spawned else None,
                    slotted=self.schedule.slotted and all_spawned,
                    request_position_rate=not all_spawned,
                    rt_priority=self.rt_priority,
                )
                # the station warms up (compiles) before the epoch is chosen: its first update on time
                self.station = st = RealtimeStation(
                    self.station_cfg,
                    ports,
                    params,
                    self.out_dir,
                    stream=_Notes(screen),
                    signing=self.signing,
                    mirrors=self.mirrors,
                )
                if self.stop_requested:
                    st.stop()
                attach_views(self, st, monitor, all_truth=len(spawned_idx) == len(cfg.vehicles))
                if self.web is not None:
                    self._start_web(st, monitor)
                t0 = time.monotonic() + START_LEAD_S
                if fm is not None:
                    fm.send(f"start {t0!r}")
                if (
                    self.radio_child is not None
                ):  # the radio on the same epoch: its fault windows are fleet time
                    peers = radio_peers(self.transport, eps, ports, printed, self.plan.spawned)
                    self.radio_child.send(" ".join([f"start {t0!r}", *peers]))
                st.start_at(t0)
                st.add_reader(truth.fileno(), lambda now: self._read_truth(truth, monitor, now))
                for tap in sitl_taps:  # SIM_STATE only: the rest of the side channel is dropped
                    st.add_reader(tap.fileno(), lambda now, tap=tap: tap.read(0.0))
                record = st.run(hook=lambda: self._turn(kids, monitor))
            except ChildError as exc:
                self.dead_child = str(exc)
            except BenchError as exc:
                self.dead_child = str(exc)
            finally:
                if self.web_feed is not None:
                    self.web_feed.close()
                if self.station is not None:
                    self.station.close()
                else:
                    for p in ports:
                        p.transport.close()
                    for m in self.mirrors:
                        m.transport.close()
                    for sock in listen.values():
                        sock.close()
                if truth is not None:
                    truth.close()
                for tap in sitl_taps:
                    tap.close()
                codes = kids.stop_all()
                collect(self, kids)
            if record is None:
                screen.note(f"gcs: the bench could not start: {self.dead_child}")
                return ExitCode.CHILD_DIED
            summary = bench_summary(self.config, record, monitor, self.views)
            bench_facts(self, summary, record, monitor, codes)
            self.alarms.finish(record.station_run_s)
            summary["alarms"] = self.alarms.summary()
            summary["view_separation"] = self.view_separation.summary()
            unheard = [
                v.name
                for v in self.station.ground.vehicles
                if v.heard_s is None or v.last_position_rx_s is None
            ]
            heard = len(unheard) < len(self.station.ground.vehicles)
            summary["checks"] += flight_failures(cfg, summary, unheard)
            write_summary(summary, self.out_dir)
            self._write_sitl_truth()
            copy_air_log(self)
            checks_ok = all(c["pass"] for c in summary["checks"])
            if self.dead_child:
                code = ExitCode.CHILD_DIED
            elif self.stop_requested:
                code = ExitCode.INTERRUPTED
            elif not heard:
                code = ExitCode.NO_VEHICLE
            elif self.check and not checks_ok:
                code = ExitCode.CHECKS_FAILED
            self.summary = summary
            if not self.quiet:
                final_note(self, summary, code)
        return code

    def _start_web(self, st, monitor: SeparationMonitor) -> None:
        """The live view (``hil/web_view.py``) with the bench's figures; its URL is a note."""
        from hil.bench.view import web_extras
        from hil.web_view import start_web

        self.web_feed = start_web(
            st,
            self.web,
            duration_s=self.duration_s,
            extra=lambda: web_extras(self, monitor),
            safety_m=self.safety_m,
        )
        self.screen.note(f"web {self.web_feed.url}")

    def _bring_up_sitl(self, kids: Children, tmp: Path, radio_eps: dict[str, str]) -> list:
        """Start the fleet's SITL processes, open their TCP links and bring them to the
        formation's start (``hil/bench/sitl.py``, ``gcs/bringup.py``); the station's
        formation then starts at the engagement, centred on the vehicles' centroid."""
        import dataclasses

        from gcs.bringup import BringupParams
        from gcs.realtime_station import Port
        from hil.bench import sitl
        from hil.compose import station_config

        cfg = self.config
        binary = sitl.sitl_binary(self.sitl_path)
        names = list(self.plan.sitl)
        takeoff_alt = -cfg.centre0_m[2]  # the formation's height above the origin
        radio_urls = None
        if self.plan.radio:  # SERIAL0 to the vehicle's link-emu endpoint (udp:HOST:PORT)
            radio_urls = {n: "udpclient:" + radio_eps[n].removeprefix("udp:") for n in names}
        vehicles = sitl.start_sitl(kids, binary, cfg, names, tmp, takeoff_alt, radio_urls)
        transports = {v.name: v.link for v in vehicles}  # each SITL connects to its own
        self.sitl_truth_rows: list[tuple] = []
        ports = [
            Port(v.url, sitl.SimStateTap(transports[v.name], self._sim_state), [v.name], [v.sysid])
            for v in vehicles
        ]
        params = BringupParams(
            takeoff=self.takeoff,
            guidance_rate_hz=cfg.guidance_rate_hz,
            simstate=True,
            takeoff_alt_m=takeoff_alt,
            course_deg=cfg.phases[0].pattern.course_deg,  # line up on the formation's course
            # through the radio: nothing streamed on SERIAL0 (the defaults file's SR0_* / MAV1_*
            # are not applied by 4.7, whose per-channel parameters exist only after boot)
            param_sets=sitl.radio_param_sets() if self.plan.radio else (),
        )
        holds = sitl.hold_points(cfg, names, takeoff_alt) if self.takeoff else None
        try:
            bring = sitl.run_bringup(
                transports,
                vehicles,
                params,
                holds,
                kids,
                note=self.screen.note,
                stop=lambda: self.stop_requested,
            )
        except BenchError:
            for p in ports:
                p.transport.close()
            raise
        centre = sitl.engagement_centre_ned(bring, cfg.origin_lla)
        self.engagement = {"centre_m": centre, "states": [v.history for v in bring.vehicles.values()]}
        self.screen.note(
            "engaged: formation time 0 now, centre N {:.1f} E {:.1f} D {:.1f} m (the vehicles' centroid)".format(
                *centre
            )
        )
        self.config = dataclasses.replace(cfg, centre0_m=centre)
        self.station_cfg = station_config(self.config)
        return ports

    def _sim_state(self, sysid: int, lla, vel_ned, roll_rad: float) -> None:
        """A SITL's SIM_STATE (its true state) once the formation flies: the separation
        monitor's truth, its alarm, and a row of sitl_truth.csv."""
        if self.station is None:
            return
        from link.wire.units import geodetic_to_ned

        now = self.station.station_now()
        pos = geodetic_to_ned(*lla, self.config.origin_lla)
        was = self.monitor.alarms
        self.monitor.observe(sysid, pos, vel_ned, now)
        if self.monitor.alarms > was:
            t, sep = self.monitor.last_alarm
            self.alarms.alarm(
                "separation",
                t,
                f"[{t:7.2f} s] ALARM separation {sep:.2f} m below the safety distance {self.monitor.safety_m:.2f} m",
            )
        if len(self.sitl_truth_rows) < 2_000_000:
            self.sitl_truth_rows.append((now, sysid, *pos, roll_rad))

    def _write_sitl_truth(self) -> None:
        rows = getattr(self, "sitl_truth_rows", None)
        if not rows:
            return
        self.out_dir.mkdir(parents=True, exist_ok=True)
        with open(self.out_dir / "sitl_truth.csv", "w") as fh:
            fh.write("station_s,sysid,north_m,east_m,down_m,roll_rad\n")
            for r in rows:
                fh.write("{:.3f},{},{:.3f},{:.3f},{:.3f},{:.5f}\n".format(*r))

    def _truth_vouch(self, source) -> bool:
        """Only a socket of the firmware-model process this bench started may send the truth."""
        return self._fm_pid is not None and owned_by(self._fm_pid, source)

    # -- during the run ----------------------------------------------------------------------------------
    def _read_truth(self, truth, monitor: SeparationMonitor, now: float) -> None:
        read_truth(self, truth, monitor, now)

    _next_view = 0.0

    def _turn(self, kids: Children, monitor: SeparationMonitor) -> None:
        dead = kids.dead()
        if dead is not None and self.dead_child is None:
            self.dead_child = dead.died()
            self.screen.note(f"gcs: {self.dead_child}; stopping")
            self.station.stop()
        drain_radio_stats(self, kids)
        if len(self.view_names) >= 2:
            self._view_alarms()
        wall = time.monotonic()
        if wall >= self._next_view:
            self._next_view = wall + (0.25 if self.screen.live else 1.0)
            if not self.quiet:
                self.screen.show(self.view(monitor))

    def _view_alarms(self) -> None:
        vehicles = {v.name: v for v in self.station.ground.vehicles}
        reports = [vehicles[n].report for n in self.view_names]
        for a in self.view_separation.update(reports, self.station.station_now()):
            self.alarms.alarm(
                "view-separation",
                a.time_s,
                f"[{a.time_s:7.2f} s] ALARM {a.pair[0]}-{a.pair[1]} {a.separation_m:.2f} m apart in the "
                f"station's view at {a.at_s:.2f} s, within its error bound {a.bound_m:.2f} m of the "
                f"safety distance {self.safety_m:.2f} m",
            )

    def view(self, monitor: SeparationMonitor) -> dict:
        """What the screen shows, as plain data (``view.py``)."""
        return bench_view(self, monitor)

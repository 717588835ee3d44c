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

import json
import math
import queue
import sys
import tempfile
import time
from pathlib import Path

from hil.bench.alarms import AlarmLog
from hil.bench.children import ChildError, Children
from hil.bench.plan import plan as make_plan
from hil.bench.plan import station_url, tool
from hil.bench.screen import BenchScreen
from hil.bench.truth_monitor import TIME_SLACK_S, SeparationMonitor, owned_by
from hil.exit_codes import ExitCode
from hil.fault_report import fault_lines, fault_report

READY_TIMEOUT_S = 180.0  # assumed: a cold numba cache compiles for up to ~1 min on a loaded 2-core machine
START_LEAD_S = 0.3  # wall seconds between the start line and time 0: the children read it first


class BenchError(RuntimeError):
    """The bench could not start: one line for the user (``ExitCode.CHILD_DIED``)."""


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
        self.station_cfg = station_config(config)
        self.schedule = report_schedule(config, radio=self.plan.radio)
        facts = self.station_cfg.facts
        self.safety_m = max(f.wingspan_m for f in facts) + max(f.gps_relative_m for f in facts)
        self.radio_stats: dict | None = None
        self.radio_final: dict | None = None
        self.firmware_summary: dict | None = None
        self.stop_requested = False
        self.station = None
        self.alarms = None  # an AlarmLog once the screen is up (hil/bench/alarms.py)
        self._radio_foreign: dict[str, int] = {}  # link-emu's foreign datagrams per port, so far
        self.dead_child: str | None = None
        self.radio_child = None  # link-emu, for radio fleets
        self.views = (None, None)  # hil.summary.StationView of the station and of the truth

    def stop(self) -> None:
        """Stop the run (safe from a signal handler)."""
        self.stop_requested = True
        if self.station is not None:
            self.station.stop()

    # -- starting -------------------------------------------------------------------------------
    def _seed_args(self) -> list[str]:
        return ["--seed", str(self.config.seed)]

    def _start_radio(self, kids: Children, tmp: Path) -> dict[str, str]:
        argv = tool("link-emu") + [
            "run",
            "--fleet",
            self.fleet_file,
            "--transport",
            self.transport,
            "--port-base",
            "0",
            "--json",
            "--stats",
            "1",
            "--speedup",
            repr(self.speedup),
            "--start-on-stdin",
            *self._seed_args(),
        ]
        if self.transport == "pty":
            (tmp / "radio").mkdir()
            argv += ["--link-dir", str(tmp / "radio")]
        le = self.radio_child = kids.start("link-emu", argv, stdin=True)
        line = le.lines(1, READY_TIMEOUT_S)[0]
        try:
            return json.loads(line)["endpoints"]
        except (ValueError, KeyError):
            raise BenchError(f"link-emu: unexpected endpoint line {line!r}") from None

    def _start_vehicles(self, kids: Children, urls: dict[str, str], truth_url: str):
        argv = tool("firmware-model") + [
            "--fleet",
            self.fleet_file,
            *self._seed_args(),
            "--speedup",
            repr(self.speedup),
            "--start-on-stdin",
            "--truth",
            truth_url,
        ]
        for name in self.plan.spawned:
            argv += ["--vehicle-url", f"{name}={urls[name]}"]
        if (
            self.config.signing_key_file is not None
        ):  # the key may be gcs --signing-key's, not the fleet file's
            argv += ["--signing-key", str(self.config.signing_key_file)]
        fm = kids.start("firmware-model", argv, stdin=True)
        lines = fm.lines(len(self.config.vehicles), READY_TIMEOUT_S)
        printed = dict(ln.split(" ", 1) for ln in lines)
        return fm, printed

    # -- the run -------------------------------------------------------------------------------------
    def run(self) -> int:
        from gcs.realtime_station import RealtimeParams, RealtimeStation, open_ports
        from hil.summary import flight_failures, write_summary
        from link.transports import open_transport

        cfg = self.config
        names = [v.name for v in cfg.vehicles]
        sysids = [v.sysid for v in cfg.vehicles]
        spawned_idx = [names.index(n) for n in self.plan.spawned]
        monitor = SeparationMonitor(
            [sysids[i] for i in spawned_idx],
            list(self.plan.spawned),
            self.safety_m,
            # a station turn up to a wall second late still takes the frames that came meanwhile
            time_slack_s=TIME_SLACK_S + self.speedup,
            vouch=self._truth_vouch,
        )
        self._fm_pid: int | None = None  # firmware-model's process: the one sender of the truth
        ports = []
        truth = listen = None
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
            try:
                truth = open_transport("udpin:127.0.0.1:0")
                truth_url = station_url(truth.endpoint)
                station_urls = dict(self.plan.connected)
                vehicle_urls: dict[str, str] = {}
                if self.plan.radio:
                    eps = self._start_radio(kids, tmp)
                    for n in self.plan.spawned:
                        station_urls[n] = station_url(eps["gcs"])
                        vehicle_urls[n] = station_url(eps[n])
                elif self.transport == "udp":
                    listen = open_transport("udpin:127.0.0.1:0")
                    for n in self.plan.spawned:
                        vehicle_urls[n] = station_url(listen.endpoint)
                else:
                    for n in self.plan.spawned:
                        vehicle_urls[n] = "pty:"
                fm, printed = self._start_vehicles(kids, vehicle_urls, truth_url)
                self._fm_pid = fm.proc.pid
                if not self.plan.radio and self.transport == "pty":
                    for n in self.plan.spawned:
                        station_urls[n] = station_url(printed[n])
                if listen is not None:  # the station's socket is already open: hand it over
                    ports = _ports_with(self.station_cfg, station_urls, listen)
                else:
                    ports = open_ports(self.station_cfg, station_urls)
                all_spawned = not self.plan.connected
                params = RealtimeParams(
                    speedup=self.speedup,
                    duration_s=self.duration_s,
                    status_every_s=0.0,
                    clock_offset_s=0.0 if all_spawned else None,
                    slotted=self.schedule.slotted and all_spawned,
                    request_position_rate=not all_spawned,
                )
                # the station warms up (compiles) before the epoch is chosen: its first update on time
                self.station = st = RealtimeStation(
                    self.station_cfg, ports, params, self.out_dir, stream=_Notes(screen), signing=self.signing
                )
                if self.stop_requested:
                    st.stop()
                self._attach_views(st, monitor, all_truth=len(spawned_idx) == len(cfg.vehicles))
                t0 = time.monotonic() + START_LEAD_S
                fm.send(f"start {t0!r}")
                if (
                    self.radio_child is not None
                ):  # the radio on the same epoch: its fault windows are fleet time
                    peers = _radio_peers(self.transport, eps, ports, printed, self.plan.spawned)
                    self.radio_child.send(" ".join([f"start {t0!r}", *peers]))
                st.start_at(t0)
                st.add_reader(truth.fileno(), lambda now: self._read_truth(truth, monitor, now))
                record = st.run(hook=lambda: self._turn(kids, monitor))
            except ChildError as exc:
                self.dead_child = str(exc)
            finally:
                if self.station is not None:
                    self.station.close()
                else:
                    for p in ports:
                        p.transport.close()
                    if listen is not None:
                        listen.close()
                if truth is not None:
                    truth.close()
                codes = kids.stop_all()
                self._collect(kids)
            if record is None:
                screen.note(f"gcs: the bench could not start: {self.dead_child}")
                return ExitCode.CHILD_DIED
            summary = _summary(cfg, record, monitor, self.views)
            summary["bench"] = {
                "transport": self.transport,
                "radio": self.plan.radio,
                "spawned": list(self.plan.spawned),
                "connected": self.plan.connected,
                "slotted": self.schedule.slotted,
                "report_phases_s": list(self.schedule.phases_s),
                "speedup": self.speedup,
                "exit_codes_of_children": codes,
                "child_died": self.dead_child,
                "interrupted": self.stop_requested,
                "setpoint_latency_s": dict(zip(self.plan.spawned, monitor.setpoint_latency_s)),
            }
            if self.radio_final is not None:
                radio = summary["link"]["radio"] = self.radio_final.get("final", self.radio_final)
                # over the station's run (link-emu's clock starts at the bench's epoch too)
                ch = radio.get("channel", {})
                if "busy_s" in ch and record.station_run_s > 0:
                    ch["utilisation_over_run"] = ch["busy_s"] / (record.station_run_s)
            if self.firmware_summary is not None:
                summary["link"]["vehicles"] = {
                    n: {k: v for k, v in c.items() if k != "sysid"}
                    for n, c in zip(
                        self.firmware_summary.get("names", []), self.firmware_summary.get("counters", [])
                    )
                }
                summary["firmware_timing"] = {
                    k: self.firmware_summary.get(k)
                    for k in ("ticks", "sim_time_s", "lateness_ms", "period_jitter_ms", "overruns", "slips")
                }
            if cfg.faults:
                summary["faults"] = fault_report(cfg, summary)
            self.alarms.finish(record.station_run_s)
            summary["alarms"] = self.alarms.summary()
            unheard = [
                v.name
                for v in self.station.ground.vehicles
                if v.heard_s is None or v.last_position_rx_s is None
            ]
            heard = len(unheard) < len(self.station.ground.vehicles)
            summary["checks"] += flight_failures(cfg, summary, unheard)
            write_summary(summary, self.out_dir)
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
                self._final_note(summary, code)
        return code

    def _truth_vouch(self, source) -> bool:
        """Only a socket of the firmware-model process this bench started may send the truth."""
        return self._fm_pid is not None and owned_by(self._fm_pid, source)

    def _attach_views(self, st, monitor: SeparationMonitor, all_truth: bool) -> None:
        """The summary's figures as the station's rows go by (``gcs/update_record.py`` hands its
        older rows on): the station's view, and with every vehicle emulated the truth's at the
        same updates. A row reaches the truth view half a record after its update, when the
        truth samples at or before it have long arrived."""
        from hil.summary import StationView

        station_view = StationView(self.config, st.shape_targets)
        st.updates.sinks.append(station_view.feed_block)
        truth_view = None
        if all_truth and monitor.index:
            truth_view = StationView(self.config, st.shape_targets)

            def feed_truth(block) -> None:
                rows = _truth_rows(self.config, monitor, block.t_form_s, block.station_s, block.centre_ned_m)
                if rows is None:
                    truth_view.incomplete = True  # a vehicle without truth yet: no truth view
                    return
                truth_view.feed(block.t_form_s, rows[1], rows[0])

            truth_view.incomplete = False
            st.updates.sinks.append(feed_truth)
        self.views = (station_view, truth_view)

    # -- during the run ----------------------------------------------------------------------------------
    def _read_truth(self, truth, monitor: SeparationMonitor, now: float) -> None:
        for _ in range(64):
            data = truth.read(0.0)
            if not data:
                break
            was = (monitor.alarms, monitor.foreign_datagrams, monitor.time_jumps)
            monitor.feed(data, now, truth.last_source)
            if monitor.alarms > was[0]:
                t, sep = monitor.last_alarm
                self.alarms.alarm(
                    "separation",
                    t,
                    f"[{t:7.2f} s] ALARM separation {sep:.2f} m below the safety distance "
                    f"{monitor.safety_m:.2f} m",
                )
            if monitor.foreign_datagrams > was[1]:
                src = truth.last_source
                self.alarms.alarm(
                    "truth-foreign",
                    now,
                    f"[{now:7.2f} s] ALARM truth channel: a datagram from {src[0]}:{src[1]} dropped "
                    f"(bound to {monitor.sender.source[0]}:{monitor.sender.source[1]})"
                    if monitor.sender.source is not None and isinstance(src, tuple)
                    else f"[{now:7.2f} s] ALARM truth channel: a datagram before the firmware-model's dropped",
                )
            if monitor.time_jumps > was[2]:
                self.alarms.alarm(
                    "truth-time",
                    now,
                    f"[{now:7.2f} s] ALARM truth channel: a frame with an implausible time_boot_ms refused",
                )

    _next_view = 0.0

    def _turn(self, kids: Children, monitor: SeparationMonitor) -> None:
        dead = kids.dead()
        if dead is not None and self.dead_child is None:
            self.dead_child = dead.died()
            self.screen.note(f"gcs: {self.dead_child}; stopping")
            self.station.stop()
        self._drain_radio_stats(kids)
        wall = time.monotonic()
        if wall >= self._next_view:
            self._next_view = wall + (0.25 if self.screen.live else 1.0)
            if not self.quiet:
                self.screen.show(self.view(monitor))

    def _drain_radio_stats(self, kids: Children) -> None:
        for c in kids.all:
            if c.name != "link-emu":
                continue
            while True:  # its statistics are JSON lines on stdout, after the endpoint line
                try:
                    line = c.stdout.get_nowait()
                except queue.Empty:
                    break
                if line is None:
                    break
                try:
                    doc = json.loads(line)
                except ValueError:
                    continue
                if "stats" in doc:
                    self.radio_stats = doc["stats"]
                    self._radio_alarms(doc["stats"])
                elif "final" in doc:
                    self.radio_final = doc
                    self._radio_alarms(doc["final"])

    def _radio_alarms(self, stats: dict) -> None:
        """An alarm for each datagram link-emu dropped from a foreign sender since its last
        statistics (``link/relay.py``: every port is bound to its one peer)."""
        foreign = stats.get("relay", {}).get("foreign_datagrams", {})
        now = self.station.now_s if self.station is not None else 0.0
        for port, n in sorted(foreign.items()):
            new = int(n) - self._radio_foreign.get(port, 0)
            if new > 0 and self.alarms is not None:
                self._radio_foreign[port] = int(n)
                self.alarms.alarm(
                    "radio-foreign",
                    now,
                    f"[{now:7.2f} s] ALARM link-emu port {port}: {new} datagram(s) from a foreign sender dropped",
                    count=new,
                )

    def _collect(self, kids: Children) -> None:
        """The children's final words: link-emu's final statistics, firmware-model's summary."""
        self._drain_radio_stats(kids)
        for c in kids.all:
            if c.name != "firmware-model":
                continue
            for line in list(c.stderr_tail):
                if line.startswith("firmware-model: summary "):
                    try:
                        self.firmware_summary = json.loads(line[len("firmware-model: summary ") :])
                    except ValueError:
                        pass

    def view(self, monitor: SeparationMonitor) -> dict:
        """What the screen shows, as plain data."""
        import numpy as np

        from gcs.shape import shape_error

        st = self.station
        now = st.now_s
        ft = st.ground.formation_time(now)
        k = self.config.phase_index_at(ft)
        ages = st.ground.report_age_s(now)
        step = st.last_step
        shape = None
        if step is not None:
            shape = shape_error(step.rel_pos_m, step.pattern, st.shape_targets[step.phase_index])
        ch = (self.radio_stats or {}).get("channel", {})
        rows = []
        spawned = list(self.plan.spawned)
        for v in st.ground.vehicles:
            i = v.index
            lat = monitor.setpoint_latency_s[spawned.index(v.name)] if v.name in spawned else None
            rows.append(
                {
                    "name": v.name,
                    "link": v.state.name,
                    "mode": "-" if v.status is None else v.status.mode_name,
                    "age_s": float(ages[i]) if np.isfinite(ages[i]) else None,
                    "rho_err_m": None if step is None else float(step.rho_m[i] - step.pattern.rho_d),
                    "shape_err_m": None if shape is None else float(shape[i]),
                    "U_mps": None if step is None else float(step.commands.U_mps[i]),
                    "phi_deg": None if step is None else math.degrees(float(step.commands.phi_rad[i])),
                    "psi_deg": None if step is None else math.degrees(float(step.commands.psi_rad[i])),
                    "setpoint_latency_s": lat,
                }
            )
        return {
            "fleet": self.config.name,
            "run": {
                "station_s": now,
                "t_form_s": ft,
                "phase": k,
                "rho_d": self.config.phases[k].pattern.rho_d,
                "duration_s": self.duration_s,
                "speedup": self.speedup,
                # over the run (link-emu's own figure counts its idle life before time 0)
                "channel_utilisation": ch["busy_s"] / now if "busy_s" in ch and now > 0 else None,
                "collisions": ch.get("collided_transmissions"),
                "min_separation_m": None if math.isinf(monitor.min_m) else monitor.min_m,
                "safety_m": self.safety_m,
                "alarms": monitor.alarms,
            },
            "vehicles": rows,
            "alarm_lines": list(self.alarms.lines) if self.alarms is not None else [],
        }

    def _final_note(self, summary: dict, code: int) -> None:
        link = summary["link"]
        radio = link.get("radio", {}).get("channel", {}) if isinstance(link.get("radio"), dict) else {}
        lines = [
            f"gcs: stopped at {summary['station_s']:.1f} s; {link.get('guidance_updates', 0)} guidance updates"
            + (
                f" at {link['achieved_guidance_rate_hz']:.2f} Hz"
                if link.get("achieved_guidance_rate_hz")
                else ""
            )
        ]
        for ph in summary["phases"]:
            se = ph.get("shape_error_m_at_end", {})
            lines.append(
                f"  phase {ph['index']} rho_d {ph['rho_d']:g}: max|radius err| {ph['max_abs_radius_error_m_at_end']:.3f} m, "
                f"shape err max {se.get('max', float('nan')):.3f} m, centroid offset "
                f"{ph.get('centroid_offset_m_at_end', float('nan')):.3f} m"
            )
        if summary.get("true_min_separation_m") is not None:
            lines.append(
                f"  true min separation {summary['true_min_separation_m']:.3f} m "
                f"(safety {self.safety_m:.2f} m, {summary['truth']['separation_alarms']} alarms)"
            )
        if radio:
            lines.append(
                f"  radio: channel {radio.get('utilisation_over_run', radio.get('utilisation', 0)):.1%}, "
                f"{radio.get('collided_transmissions', 0)} collisions"
            )
        foreign = {
            k: n for k, n in summary.get("alarms", {}).get("by_kind", {}).items() if k != "separation" and n
        }
        if foreign:
            lines.append(
                "  ATTACKED: foreign traffic refused ("
                + ", ".join(f"{k} {n}" for k, n in foreign.items())
                + "); every port stayed bound to its own peer"
            )
        fs = sum(v.get("failsafe_engaged", 0) for v in link.get("vehicles", {}).values())
        lines.append(f"  failsafes {fs}")
        lines += [f"  {ln}" for ln in fault_lines(summary.get("faults", []))]
        for c in summary["checks"]:
            lines.append(f"  [{'PASS' if c['pass'] else 'FAIL'}] {c['name']}: {c['value']:.3f}")
        lines.append(
            f"wrote {self.out_dir}/ (summary.json, telemetry.tlog); exit {code}: {ExitCode(code).meaning}"
        )
        for ln in lines:
            self.screen.note(ln)


def _radio_peers(transport: str, eps: dict, ports, printed: dict, spawned) -> list[str]:
    """link-emu's endpoints' peers, ``NAME=udp:HOST:PORT``, for its start line: the station's
    socket for the ground endpoint, firmware-model's for each vehicle's. link-emu binds each
    endpoint to its peer before it reads a datagram, so a local process that sends first (an
    empty datagram, an announcement, is enough to bind a UDP endpoint on first use) takes
    none of them. Over ptys there is nothing to bind."""
    if transport != "udp":
        return []
    gcs_url = station_url(eps["gcs"])
    peers = [f"gcs={p.transport.endpoint}" for p in ports if p.url == gcs_url][:1]
    peers += [f"{n}={printed[n]}" for n in spawned if printed.get(n, "").startswith("udp:")]
    return peers


def _ports_with(station_cfg, urls: dict[str, str], listen) -> list:
    """The station's ports when its listening socket for the spawned vehicles is already open:
    that socket for them (told apart by sysid), one transport per other URL."""
    from gcs.realtime_station import Port
    from link.transports import open_transport

    groups: dict[str, list] = {}
    spawned = []
    for v in station_cfg.vehicles:
        if v.name in urls:
            groups.setdefault(urls[v.name], []).append(v)
        else:
            spawned.append(v)
    ports = [Port("udpin:127.0.0.1:0", listen, [v.name for v in spawned], [v.sysid for v in spawned])]
    try:
        for url, vs in groups.items():
            ports.append(Port(url, open_transport(url), [v.name for v in vs], [v.sysid for v in vs]))
    except Exception:
        for p in ports[1:]:
            p.transport.close()
        raise
    return ports


def _truth_rows(config, monitor: SeparationMonitor, t_s, station_s, centre_ned_m):
    """The truth's positions relative to the centre (k, n, 3) and radius errors (k, n) at the
    updates of station times ``station_s``; None while a vehicle has no truth sample."""
    import numpy as np

    from gcs.potential import pattern_rho

    pos = monitor.truth_at(station_s)
    if pos is None:
        return None
    rel = pos - np.asarray(centre_ned_m)[:, None, :]
    err = np.empty(rel.shape[:2])
    for k, t in enumerate(t_s):
        pattern = config.phases[config.phase_index_at(float(t))].pattern
        err[k] = pattern_rho(rel[k], pattern) - pattern.rho_d
    return rel, err


def _summary(config, record, monitor: SeparationMonitor, views=(None, None)) -> dict:
    """``summary.json`` of a bench run, in the lockstep schema.

    When every vehicle is emulated, the phase figures (radius, shape and centroid errors) are
    the TRUTH's at each guidance update, from the side channel, as lockstep's are: the station's
    own view hides the GPS error the receivers share (the centroid offset), so it cannot be
    compared with lockstep. The station's view is kept beside it (``station_view``). With a
    connected vehicle there is no truth for it, and the station's view is the summary's.
    ``views``: the station's and the truth's ``hil.summary.StationView`` that the record's
    older rows went to during the run (``BenchSession._attach_views``); the truth's is None
    without truth for every vehicle.
    """
    import dataclasses

    from hil.summary import summarise_station_view

    station_view, truth_view = views
    truth = monitor.summary() if monitor.index else None
    station = summarise_station_view(config, record, truth=truth, view=station_view)
    if truth_view is None or truth_view.incomplete or (record.t_s.size == 0 and truth_view.rows_in == 0):
        return station
    rows = _truth_rows(config, monitor, record.t_s, record.station_s, record.centre_ned_m)
    if rows is None:
        return station
    truth_record = dataclasses.replace(record, pos_form_m=rows[0], radius_error_m=rows[1])
    out = summarise_station_view(config, truth_record, truth=truth, view=truth_view)
    out["position_view"] = "truth"
    out["truth"]["truth_at_extrapolated"] = dict(monitor.extrapolated)
    out["station_view"] = {
        k: station[k]
        for k in ("phases", "min_separation_m", "min_separation_at_s", "min_separation_pair", "checks")
    }
    return out

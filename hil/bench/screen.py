"""The bench's live status screen (rich), or one plain line per second when stdout is no terminal.

Per vehicle: link state, mode, report age, radius error, shape error, the last command (U, phi,
psi) and the latency of its last setpoint (the truth side channel's, when the vehicle is
emulated: the time from the station's write to the vehicle applying it is not visible to a
station otherwise). Per run: the formation time and phase, the radio channel's utilisation and
collisions (link-emu's own statistics), the true minimum separation so far against the safety
distance, and the alarms.
"""

from __future__ import annotations

import math
from collections import Counter

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text


def _f(x, fmt: str, none: str = "-") -> str:
    return none if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


PLAIN_VEHICLES_MAX = 8  # a plain line names every vehicle up to this many


def _vehicle_part(run: dict, v: dict) -> str:
    return (
        f"{v['name']} {v['link']} {v['mode']} age {_f(v['age_s'], '.2f')}s rho_err {_f(v['rho_err_m'], '+.2f')}m "
        + _last(run, v)
    )


def _worst(vehicles: list[dict], key: str, unit: str) -> str:
    known = [v for v in vehicles if v[key] is not None and math.isfinite(v[key])]
    if not known:
        return "-"
    v = max(known, key=lambda v: abs(v[key]))
    return f"{abs(v[key]):.2f} {unit} ({v['name']})"


def _fleet_tally(vehicles: list[dict]) -> str:
    def count(key: str) -> str:
        return " ".join(f"{k} {c}" for k, c in Counter(str(v[key]) for v in vehicles).most_common())

    return (
        f"{len(vehicles)} vehicles: {count('link')}; {count('mode')}; age max {_worst(vehicles, 'age_s', 's')}; "
        f"|rho_err| max {_worst(vehicles, 'rho_err_m', 'm')}"
    )


class BenchScreen:
    """Renders :meth:`view` of a bench session; live on a terminal, else plain lines."""

    def __init__(self, stream, live: bool | None = None) -> None:
        self.console = Console(file=stream)
        self.live = self.console.is_terminal if live is None else live
        self._live: Live | None = None
        self.stream = stream

    def __enter__(self) -> BenchScreen:
        if self.live:
            self._live = Live(console=self.console, refresh_per_second=4, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._live is not None:
            self._live.__exit__(*exc)
            self._live = None

    def show(self, view: dict) -> None:
        if self._live is not None:
            self._live.update(self.render(view))
        else:
            self.stream.write(self.line(view) + "\n")
            self.stream.flush()

    def note(self, text: str) -> None:
        """An event line (a state change, an alarm) above the screen, or in the plain log."""
        if self._live is not None:
            self._live.console.print(text, markup=False, highlight=False)
        else:
            self.stream.write(text + "\n")
            self.stream.flush()

    @staticmethod
    def line(view: dict) -> str:
        """One plain line: every vehicle up to :data:`PLAIN_VEHICLES_MAX`; a larger fleet as a
        tally (link states, modes, the largest report age and radius error, with whose) and the
        first of the vehicles that are not LIVE and GUIDED, so that a line stays readable (100
        vehicles in full were 6 kB a second)."""
        run = view["run"]
        vehicles = view["vehicles"]
        if len(vehicles) <= PLAIN_VEHICLES_MAX:
            vs = " | ".join(_vehicle_part(run, v) for v in vehicles)
        else:
            odd = [v for v in vehicles if v["link"] != "LIVE" or v["mode"] != "GUIDED"]
            vs = _fleet_tally(vehicles) + "".join(
                " | " + _vehicle_part(run, v) for v in odd[:PLAIN_VEHICLES_MAX]
            )
            if len(odd) > PLAIN_VEHICLES_MAX:
                vs += f" | and {len(odd) - PLAIN_VEHICLES_MAX} more not LIVE and GUIDED"
        return (
            f"[{run['station_s']:7.2f} s] t_form {run['t_form_s']:6.2f} phase {run['phase']} "
            f"chan {_f(run['channel_utilisation'], '.0%')} coll {_f(run['collisions'], 'd')} "
            f"min_sep {_f(run['min_separation_m'], '.2f')}m alarms {run['alarms']} | {vs}"
        )

    @staticmethod
    def render(view: dict):
        run = view["run"]
        head = Text(
            f"{view['fleet']}  t_form {run['t_form_s']:6.1f} / {run['duration_s']:g} s   phase {run['phase']} "
            f"(rho_d {run['rho_d']:g} m)   speedup {run['speedup']:g}x\n"
            f"channel {_f(run['channel_utilisation'], '.1%')}  collisions {_f(run['collisions'], 'd')}   "
            f"min separation {_f(run['min_separation_m'], '.2f')} m (safety {run['safety_m']:.2f} m)   "
            f"alarms {run['alarms']}"
        )
        t = Table(expand=False)
        for col in (
            "vehicle",
            "link",
            "mode",
            "report age",
            "rho err",
            "shape err",
            "h",
            "U",
            "phi",
            "psi",
            "setpoint latency" if run.get("changes") is None else "changes held",
        ):
            t.add_column(col, justify="right" if col not in ("vehicle", "link", "mode") else "left")
        for v in view["vehicles"]:
            t.add_row(
                v["name"],
                v["link"],
                v["mode"],
                _f(v["age_s"], ".2f") + " s",
                _f(v["rho_err_m"], "+.2f") + " m",
                _f(v["shape_err_m"], ".2f") + " m",
                _f(v["shape_h_m"], "+.2f") + " m",
                _f(v["U_mps"], ".1f") + " m/s",
                _f(v["phi_deg"], "+.1f") + " deg",
                _f(v["psi_deg"], "+.1f") + " deg",
                _last(run, v, table=True),
            )
        alarms = Text(
            "\n".join(view["alarm_lines"][-5:]) or "no alarms",
            style="bold red" if view["alarm_lines"] else "green",
        )
        return Group(head, t, alarms)


def _last(run: dict, v: dict, table: bool = False) -> str:
    """A vehicle's last figure: its setpoint latency, or under onboard guidance (no setpoints)
    how many of the formation's changes it has acknowledged."""
    n = run.get("changes")
    if n is not None:
        return f"{v['changes_held']}/{n}" if table else f"held {v['changes_held']}/{n}"
    return (
        _f(v["setpoint_latency_s"], ".3f") + " s" if table else f"lat {_f(v['setpoint_latency_s'], '.3f')}s"
    )

"""The parameter protocol: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE.

The table, its accessors and its refusals are ``firmware/params.py``; this is its service, as
ArduPilot's GCS_Param.cpp is. The list goes out paced at ``param_rate_hz`` (a new request
restarts it), a read is answered at once (an unknown name or index: nothing, as ArduPilot), a
set is answered with the value now in force, refused or not; refusals and unknown names are
announced in a STATUSTEXT.
"""

from __future__ import annotations

from collections import deque

from firmware_model.firmware.mavlink.outbox import Outbox
from firmware_model.firmware.mavlink.timing import EPS_S
from firmware_model.firmware.params import BY_NAME, PARAMS, param_name
from link.wire import mavlink


class ParameterService:
    """Serves ``params.PARAMS`` on ``vehicle``.

    Parameters
    ----------
    vehicle : firmware_model.firmware.endpoint.VehicleEndpoint
        What the table's accessors read and write (``ParamSpec.get`` / ``set`` / ``refusal``).
    outbox : Outbox
    counters : dict
        The endpoint's (``param_values_sent``, ``param_sets``, ``param_sets_refused``,
        ``param_unknown``).
    rate_hz : float
        PARAM_VALUEs per second while sending the whole list.
    now_s : float
        Start time.
    """

    def __init__(self, vehicle, outbox: Outbox, counters: dict[str, int], rate_hz: float, now_s: float):
        self.vehicle = vehicle
        self.outbox = outbox
        self.counters = counters
        self.rate_hz = rate_hz
        self._queue: deque[int] = deque()  # indices still to send of a PARAM_REQUEST_LIST
        self._next_s = now_s

    def _value(self, index: int):
        spec = PARAMS[index]
        self.counters["param_values_sent"] += 1
        return self.outbox.mav.param_value_encode(
            spec.name.encode("ascii"), float(spec.get(self.vehicle)), spec.mav_type, len(PARAMS), index
        )

    def on_request_list(self, msg, now_s: float) -> None:
        self._queue = deque(range(len(PARAMS)))  # a new request restarts the list
        self._next_s = now_s

    def on_request_read(self, msg, now_s: float) -> None:
        index = int(msg.param_index)
        if index < 0:
            index = BY_NAME.get(param_name(msg.param_id), -1)
        if not 0 <= index < len(PARAMS):
            self.counters["param_unknown"] += 1  # ArduPilot sends nothing either
            return
        self.outbox.send(self._value(index))

    def on_set(self, msg, now_s: float) -> None:
        name = param_name(msg.param_id)
        index = BY_NAME.get(name)
        if index is None:
            self.counters["param_unknown"] += 1
            self.outbox.statustext(mavlink.MAV_SEVERITY_WARNING, f"Unknown parameter {name}", now_s)
            return
        spec = PARAMS[index]
        value = float(msg.param_value)
        why = spec.refusal(self.vehicle, value, int(msg.param_type))
        if why is None:
            spec.set(self.vehicle, value)
            self.counters["param_sets"] += 1
        else:
            self.counters["param_sets_refused"] += 1
            self.outbox.statustext(mavlink.MAV_SEVERITY_WARNING, f"{spec.name} refused: {why}", now_s)
        self.outbox.send(self._value(index))  # the value now in force, as ArduPilot answers

    def poll(self, now_s: float) -> None:
        """Queue the list's PARAM_VALUEs that are due."""
        while self._queue and now_s + EPS_S >= self._next_s:
            self.outbox.send(self._value(self._queue.popleft()))
            self._next_s += 1.0 / self.rate_hz
            if self._next_s <= now_s - 1.0:  # fell far behind: do not burst
                self._next_s = now_s

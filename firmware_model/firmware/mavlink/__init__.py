"""The vehicle's MAVLink services, one module each, composed by ``firmware/endpoint.py``.

As ArduPilot splits its GCS_MAVLink library (GCS_Param.cpp, GCS_Signing.cpp, ...) and MAVSDK has
one plugin per service. The endpoint (``VehicleEndpoint``) parses, checks each message's
addressing and routes it to the service that owns it; each service is a small class holding its
own state, given its collaborators explicitly. None of them imports the endpoint.

=================== ===================== ==============================================================
module              class                 what it holds
=================== ===================== ==============================================================
``outbox.py``       ``Outbox``            frames out: packing, the queue bound, the TDMA slot, STATUSTEXT
``telemetry.py``    ``Telemetry``         the messages built from the vehicle's state (HEARTBEAT, ...)
``streams.py``      ``Streams``           stream scheduling: rates, SET_MESSAGE_INTERVAL, SR0_* values
``parameters.py``   ``ParameterService``  PARAM_REQUEST_LIST / _READ / PARAM_SET (table: ``params.py``)
``commands.py``     ``Commands``          COMMAND_LONG / COMMAND_INT / SET_MODE and their COMMAND_ACKs
``mission.py``      ``MissionService``    MISSION_*: the mission, fence and rally lists (empty)
``setpoint.py``     ``SetpointIntake``    SET_ATTITUDE_TARGET (``link.wire.Setpoint``), both profiles
``navigation.py``   ``Navigation``        mode requests, the command-loss failsafe, LOITER / RTL
``timing.py``                             due-time arithmetic the schedules share
=================== ===================== ==============================================================
"""

"""Fuzzing in the default suite: seeded, bounded Hypothesis runs into the four
places input reaches, each held to its bar (``tests/support/fuzz_targets.py``): nothing escapes, and valid
traffic after the garbage is still served. The long run is ``tools/fuzz_soak.py``."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from link import wire
from tests.support.fuzz_targets import (
    FUZZ_MSGIDS,
    FleetTarget,
    Mutator,
    RadioTarget,
    ServiceLost,
    StationTarget,
    VehicleTarget,
    fleet_examples,
    frame_with_crc,
    make_target,
    mutator_for,
    vehicle_corpus,
)

BOUNDED = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def frames_strategy(corpus: list[bytes]):
    """Random bytes, corpus frames with bytes overwritten, and frames of handled messages with
    arbitrary payloads and a correct CRC (so the handlers are reached, not only the parser)."""
    overwritten = st.builds(
        lambda frame, edits: bytes(_edit(frame, edits)),
        st.sampled_from(corpus),
        st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=6),
    )
    structured = st.builds(
        lambda msgid, payload, sysid: frame_with_crc(msgid, payload, sysid, 190 if sysid == 255 else 1),
        st.sampled_from(FUZZ_MSGIDS),
        st.binary(max_size=80),
        st.sampled_from([0, 1, 2, 3, 51, 255]),
    )
    one = st.one_of(st.binary(max_size=300), overwritten, structured)
    return st.lists(one, min_size=1, max_size=25)


def _edit(frame: bytes, edits) -> bytearray:
    b = bytearray(frame)
    for at, value in edits:
        if at < len(b):
            b[at] = value
        else:
            b.append(value)
    return b


@pytest.fixture(scope="module")
def design():
    from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams

    return VehicleBatch([InitialCondition()], VehicleParams()).design


_vehicle_corpus = vehicle_corpus(wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID))
_station_corpus = StationTarget(np.random.default_rng(0)).corpus()


@BOUNDED
@given(inputs=frames_strategy(_vehicle_corpus))
def test_vehicle_endpoint_survives_and_still_serves(design, inputs):
    target = VehicleTarget(np.random.default_rng(1), design=design)
    for data in inputs:
        target.feed(data)
    target.serve()  # mode ACKed, setpoint applied, a fix sent


@BOUNDED
@given(inputs=frames_strategy(_station_corpus))
def test_station_endpoint_survives_and_still_serves(inputs):
    target = StationTarget(np.random.default_rng(1))
    for data in inputs:
        target.feed(data)
    target.serve()  # heartbeats counted, positions handled, a setpoint to each vehicle


@settings(BOUNDED, max_examples=15)
@given(inputs=frames_strategy(_vehicle_corpus + _station_corpus))
def test_radio_network_survives_and_still_carries_frames(inputs):
    target = RadioTarget(np.random.default_rng(1))
    for data in inputs:
        target.feed(data)
    target.serve()  # a ground frame reaches every vehicle, a vehicle frame the ground, intact


@pytest.fixture(scope="module")
def fleet_target(repo_root):
    target = make_target("fleet", np.random.default_rng(1), repo_root)
    yield target
    target.close()


def test_the_fleet_target_reads_the_root_it_is_given_and_writes_to_a_temporary_directory(tmp_path, repo_root):
    """The corpus comes from the root the caller names (not from a path beside the module,
    which an installed copy would not have), and the per-input file from ``tempfile``."""
    (tmp_path / "examples").mkdir()
    shutil.copy(repo_root / "examples" / "paper.toml", tmp_path / "examples" / "only.toml")
    target = make_target("fleet", np.random.default_rng(1), tmp_path)
    try:
        assert target.examples == [tmp_path / "examples" / "only.toml"]
        assert target.corpus() == [(repo_root / "examples" / "paper.toml").read_bytes()]
        assert target.path.parent.parent == Path(tempfile.gettempdir())
        target.feed(b"[fleet\n")
        target.serve()
        assert target.stats()["refused"] == 1
    finally:
        target.close()
    assert not target.path.parent.exists()
    assert fleet_examples(repo_root) == sorted((repo_root / "examples").glob("*.toml"))
    with pytest.raises(FileNotFoundError, match="repository root"):
        make_target("fleet", np.random.default_rng(1), tmp_path / "nowhere")
    with pytest.raises(ValueError):
        FleetTarget(np.random.default_rng(1), [])


@BOUNDED
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 20))
def test_fleet_loader_refuses_mutated_files_with_one_line(fleet_target, seed, count):
    mutator = fleet_target.mutator(np.random.default_rng(seed))
    for _ in range(count):
        fleet_target.feed(mutator.next())  # raises ServiceLost on anything but FleetError (one line)
    fleet_target.serve()  # the valid file still loads, unchanged


def test_the_mutator_makes_every_kind_of_input_and_the_soak_loop_keeps_the_bar():
    """A short run of the soak's own loop (tools/fuzz_soak.py's random engine) per target."""
    rng = np.random.default_rng(7)
    for target in (StationTarget(rng), RadioTarget(rng)):
        mutator = mutator_for(target, np.random.default_rng(3))
        for k in range(400):
            target.feed(mutator.next())
            if k % 200 == 199:
                target.serve()
        assert target.stats()["rounds"] == 2
    m = Mutator(_vehicle_corpus, np.random.default_rng(0))
    parsed = [len(wire.WireCodec(1, 1).parse(m.next())) for _ in range(300)]
    assert sum(p > 0 for p in parsed) > 50  # valid frames (structured, or mutations that kept one)
    assert sum(p == 0 for p in parsed) > 50  # and garbage
    with pytest.raises(ValueError):
        Mutator([], rng)


def test_a_lost_service_is_reported_not_swallowed():
    target = StationTarget(np.random.default_rng(0))
    target.vehicles[1] = type(target.vehicles[2])(9, 1)  # sysid 1's traffic now comes from sysid 9
    with pytest.raises(ServiceLost, match="heartbeats"):
        target.serve()

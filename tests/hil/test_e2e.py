"""E2E protection: CRC-8 (profile 2, via cantools/crccheck) and the rolling-counter supervision."""

from __future__ import annotations

import can
import pytest
from cantools.autosar.end_to_end import check_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import e2e
from dbc.codec import Codec, FrameError, RejectKind
from dbc.e2e import CounterCheck, CounterStatus

CODEC = Codec()
SAFETY = (
    "VEH_Steering",
    "VEH_Inertial",
    "VEH_WheelSpeeds",
    "VEH_BrakePressure",
    "VEH_Sideslip",
    "ESC_BrakeRequest",
    "ESC_Status",
    "HIL_Clock",
)


def _frame(name: str, counter: int = 0) -> can.Message:
    msg = CODEC.message(name)
    values = {
        s.name: (s.minimum + s.maximum) / 2 if s.name != "VEH_Sideslip_Status" else 1
        for s in msg.signals
        if not s.name.endswith(("_CRC", "_Counter"))
    }
    values = {k: round(v) if msg.get_signal_by_name(k).scale == 1 else v for k, v in values.items()}
    return CODEC.encode(name, values, counter=counter)


@pytest.mark.parametrize("name", SAFETY)
def test_crc_is_autosar_profile2_per_counter_data_id(name):
    msg = CODEC.message(name)
    cfg = e2e.config_of(msg)
    for c in (0, 5, 15):
        data = bytes(_frame(name, c).data)
        assert check_profile2_crc(data, cfg.data_id(c)) is True
        assert check_profile2_crc(data, cfg.data_id((c + 1) % 16)) is False


@pytest.mark.parametrize("name", SAFETY)
def test_every_single_bit_error_is_rejected(name):
    data = bytearray(_frame(name, 3).data)
    for bit in range(8 * len(data)):
        bad = bytearray(data)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(FrameError) as err:
            CODEC.decode(
                can.Message(arbitration_id=CODEC.message(name).frame_id, data=bad, is_extended_id=False)
            )
        assert err.value.kind in (RejectKind.CRC, RejectKind.RANGE)


def test_frame_copied_to_another_identifier_is_rejected():
    data = _frame("VEH_Inertial").data
    with pytest.raises(FrameError) as err:
        CODEC.decode(
            can.Message(
                arbitration_id=CODEC.message("VEH_Steering").frame_id, data=data, is_extended_id=False
            )
        )
    assert err.value.kind is RejectKind.CRC


def test_wrong_length_is_rejected_before_the_crc():
    f = _frame("ESC_BrakeRequest")
    with pytest.raises(FrameError) as err:
        CODEC.decode(can.Message(arbitration_id=f.arbitration_id, data=f.data[:7], is_extended_id=False))
    assert err.value.kind is RejectKind.LENGTH


def test_unknown_identifier_is_rejected():
    with pytest.raises(FrameError) as err:
        CODEC.decode(can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False))
    assert err.value.kind is RejectKind.UNKNOWN_ID


def test_counter_supervision_states():
    c = CounterCheck(max_delta=2)
    assert c.step(14) is CounterStatus.OK  # first frame
    assert c.step(15) is CounterStatus.OK
    assert c.step(0) is CounterStatus.OK  # wrap-around
    assert c.step(0) is CounterStatus.REPEATED  # frozen / duplicated
    assert c.step(2) is CounterStatus.OK_LOST  # one frame lost, still within max_delta
    assert c.step(9) is CounterStatus.WRONG_SEQUENCE  # jump
    assert c.step(10) is CounterStatus.OK  # resynchronised on the jumped sequence
    strict = CounterCheck(max_delta=1)
    strict.step(0)
    assert strict.step(2) is CounterStatus.WRONG_SEQUENCE


def test_tx_counter_rolls_over_and_restarts_per_run():
    codec = Codec()
    counters = [
        codec.decode(codec.encode("HIL_Clock", {"HIL_Clock_Tick": i, "HIL_Clock_Run": 0})).counter
        for i in range(18)
    ]
    assert counters == [*range(16), 0, 1]
    codec.reset_counters()
    assert codec.decode(codec.encode("HIL_Clock", {"HIL_Clock_Tick": 0, "HIL_Clock_Run": 0})).counter == 0


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(SAFETY), noise=st.binary(min_size=8, max_size=8), counter=st.integers(0, 15))
def test_random_payload_never_passes_with_a_wrong_crc(name, noise, counter):
    """A payload whose byte 0 is not its CRC is rejected; with the right CRC it decodes or is out of range."""
    msg = CODEC.message(name)
    cfg = e2e.config_of(msg)
    data = bytearray(noise)
    data[1] = (data[1] & 0xF0) | counter
    good = e2e.crc(bytes(data), cfg)
    data[0] = (good + 1) % 256
    with pytest.raises(FrameError) as err:
        CODEC.decode(can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False))
    assert err.value.kind is RejectKind.CRC
    data[0] = good
    try:
        CODEC.decode(can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False))
    except FrameError as exc:
        assert exc.kind is RejectKind.RANGE

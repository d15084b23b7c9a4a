"""Settings of the R13-H test procedure and of the in-process closed loop (``hil/r13h.yaml``).

Every number of the procedure lives in the YAML with its source next to it; these
frozen dataclasses declare the types and the admissible ranges, which
:func:`hil.settings.load` checks once, at load time. Units are the ones the
regulation writes (deg, km/h, g, s) because that is how the test is specified and
audited; :mod:`hil.r13h` converts to SI at its edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from dbc.fieldmeta import meta

DEFAULT_PATH = Path(__file__).with_name("r13h.yaml")

G_MPS2 = 9.80665  # standard gravity: the regulation's "g"


@dataclass(frozen=True)
class FilterSettings:
    """Phaseless Butterworth low-pass filters: ``order`` is applied forward and backward (2x poles)."""

    order: int = field(metadata=meta("-", ge=1, le=10))
    swa_cutoff_hz: float = field(metadata=meta("Hz", gt=0.0))
    yaw_rate_cutoff_hz: float = field(metadata=meta("Hz", gt=0.0))
    ay_cutoff_hz: float = field(metadata=meta("Hz", gt=0.0))


@dataclass(frozen=True)
class SisSettings:
    """Slowly increasing steer: determines the steering amplitude A."""

    speed_kph: float = field(metadata=meta("km/h", gt=0.0, le=250.0))
    swa_rate_dps: float = field(metadata=meta("deg/s", gt=0.0, le=100.0))
    lead_s: float = field(metadata=meta("s", ge=1.0, le=10.0))
    ay_stop_g: float = field(metadata=meta("g", gt=0.0, le=1.5))
    max_swa_deg: float = field(metadata=meta("deg", gt=0.0, le=720.0))
    runs_per_direction: int = field(metadata=meta("-", ge=1, le=10))
    target_ay_g: float = field(metadata=meta("g", gt=0.0, le=1.0))
    fit_ay_min_g: float = field(metadata=meta("g", ge=0.0, le=1.0))
    fit_ay_max_g: float = field(metadata=meta("g", gt=0.0, le=1.0))
    rounding_deg: float = field(metadata=meta("deg", gt=0.0, le=1.0))


@dataclass(frozen=True)
class SwdSettings:
    """Sine with dwell: steering profile and amplitude series."""

    speed_kph: float = field(metadata=meta("km/h", gt=0.0, le=250.0))
    frequency_hz: float = field(metadata=meta("Hz", gt=0.0, le=5.0))
    dwell_s: float = field(metadata=meta("s", ge=0.0, le=5.0))
    first_amplitude_A: float = field(metadata=meta("A", gt=0.0))
    step_A: float = field(metadata=meta("A", gt=0.0))
    final_min_A: float = field(metadata=meta("A", gt=0.0))
    final_min_deg: float = field(metadata=meta("deg", gt=0.0, le=1000.0))
    cap_deg: float = field(metadata=meta("deg", gt=0.0, le=1000.0))
    lead_s: float = field(metadata=meta("s", ge=1.0, le=10.0))
    tail_s: float = field(metadata=meta("s", ge=2.0, le=20.0))


@dataclass(frozen=True)
class CriteriaSettings:
    """Data processing and pass/fail thresholds of the sine-with-dwell evaluation."""

    zeroing_rate_dps: float = field(metadata=meta("deg/s", gt=0.0))
    zeroing_hold_s: float = field(metadata=meta("s", ge=0.0, le=2.0))
    zeroing_window_s: float = field(metadata=meta("s", gt=0.0, le=5.0))
    bos_deg: float = field(metadata=meta("deg", gt=0.0, le=45.0))
    peak_prominence_dps: float = field(metadata=meta("deg/s", ge=0.0, le=10.0))
    j1_delay_s: float = field(metadata=meta("s", gt=0.0))
    j2_delay_s: float = field(metadata=meta("s", gt=0.0))
    j1_max_pct: float = field(metadata=meta("%", gt=0.0, le=100.0))
    j2_max_pct: float = field(metadata=meta("%", gt=0.0, le=100.0))
    displacement_delay_s: float = field(metadata=meta("s", gt=0.0, le=5.0))
    displacement_min_m: float = field(metadata=meta("m", gt=0.0))
    responsiveness_min_A: float = field(metadata=meta("A", gt=0.0))


@dataclass(frozen=True)
class ClosedLoopSettings:
    """How the in-process closed loop steps the plant and records the run."""

    input_step_s: float = field(metadata=meta("s", gt=0.0, le=0.01))
    record_period_s: float = field(metadata=meta("s", gt=0.0, le=0.01))


@dataclass(frozen=True)
class CampaignSettings:
    """The fault campaign's manoeuvre: a sine with dwell of the ``swd`` section's speed, frequency
    and dwell, at ``amplitude_A`` x A, the faults injected while the ESC brakes in the dwell."""

    a_deg: float = field(metadata=meta("deg", gt=0.0, le=100.0))
    amplitude_A: float = field(metadata=meta("A", gt=0.0, le=20.0))
    t_start_s: float = field(metadata=meta("s", ge=0.0, le=5.0))
    # the fault catalogue's common timings (hil/faults/catalogue.yaml), on the run's axis
    onset_s: float = field(metadata=meta("s", gt=0.0, le=10.0))
    run_s: float = field(metadata=meta("s", gt=0.0, le=30.0))
    settle_s: float = field(metadata=meta("s", ge=0.0, le=30.0))

    def __post_init__(self) -> None:
        if self.onset_s >= self.run_s > 0.0:
            raise ValueError(f"onset_s = {self.onset_s} s is not within a run (run_s = {self.run_s} s)")


@dataclass(frozen=True)
class TestSettings:
    """Everything ``hil/r13h.yaml`` holds."""

    __test__ = False  # not a pytest test class, despite the name

    filters: FilterSettings
    sis: SisSettings
    swd: SwdSettings
    criteria: CriteriaSettings
    closed_loop: ClosedLoopSettings
    campaign: CampaignSettings

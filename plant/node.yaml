# Plant process settings (plant/node.py, PlantNodeConfig).
input_step_s: 0.001             # steering and held requests applied every 1 ms (as the in-process loop)
sensor_period_s: 0.010          # VEH_* frames (DBC GenMsgCycleTime 10 ms)
tick_period_s: 0.020            # HIL_Clock / the ECU's tick (DBC 20 ms)
record_period_s: 0.010          # plant trace sample period
send_sideslip: true             # the optical sideslip sensor is fitted
request_timeout_s: 0.060        # no valid ESC_BrakeRequest for 60 ms (3 ECU cycles) -> release (fail-safe)
answer_timeout_s: 1.0           # lockstep: wall time to wait for the ECU's answer to a tick

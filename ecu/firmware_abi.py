"""What the C firmware and Python share apart from the law's tables, defined once, here.

``brakehil codegen`` writes these values into ``firmware_c/generated/enmpc_abi.h`` (included by
``firmware_c/include/enmpc.h``); the ctypes binding (:mod:`ecu.firmware`) and the reference
evaluators (:mod:`ecu.explicit.artifact`, :mod:`ecu.explicit.packed`) import them from this
module. A test checks that the committed header is what this module generates.

- :data:`ABI_VERSION`: version of the binary interface (struct layouts and function signatures);
  the binding refuses a library that reports another one.
- The flag bits of ``enmpc_eval_t::flags`` and ``enmpc_output_t::flags`` (``ENMPC_FLAG_<NAME>``
  in C): bits 0-4, 9 and 10 are set by the law evaluation (C and both Python evaluators alike),
  bits 5-8 by the C's layer 3 and controller step only. :data:`FLAGS` lists them with their meaning, in
  bit order; its names are also the keys of the ECU's diagnostics.
- :data:`FALLBACK_HOLD_MAX`: consecutive fallback ticks for which the C controller step holds
  the previous control before it releases it to zero.
- :data:`NP` and :data:`NU`: the law's parameters x_p = [e, alpha_R, v, delta] and outputs u (one
  longitudinal tyre force per wheel); written into each law's ``enmpc_law_data.h``
  (``ENMPC_N_PARAMS``, ``ENMPC_N_OUTPUTS``) and used by the OCP, the law format and the binding.
- The wheel order of every per-wheel array (:data:`dbc.contract.WHEELS`, the bus's order) and the
  number of front wheels: ``brakehil codegen`` writes them into
  ``firmware_c/include/enmpc_consts.h`` (``ENMPC_N_WHEELS``, ``ENMPC_WHEEL_<W>``,
  ``ENMPC_N_FRONT_WHEELS``), the same for every law; ``enmpc.h`` refuses to compile tables whose
  outputs are not one per wheel.
"""

from __future__ import annotations

from dbc.contract import WHEELS as WHEELS  # re-exported: the wheel order the C shares

ABI_VERSION = 1

NP = 4  # parameters x_p of the law: [e, alpha_R, v, delta]
NU = len(WHEELS)  # outputs u of the law: one longitudinal tyre force per wheel, in WHEELS order
# the front axle's wheels; they come first (a test checks it): wheel i is a front wheel when
# i < len(FRONT_WHEELS), as the C's ENMPC_N_FRONT_WHEELS
FRONT_WHEELS = tuple(w for w in WHEELS if w.startswith("F"))

FLAG_CLAMPED = 0x0001
FLAG_NO_REGION = 0x0002
FLAG_NAN_INPUT = 0x0004
FLAG_SATURATED = 0x0008
FLAG_MIRRORED = 0x0010
FLAG_FALLBACK = 0x0020
FLAG_INFEASIBLE = 0x0040
FLAG_INACTIVE = 0x0080
FLAG_HOLD_EXPIRED = 0x0100
FLAG_ZERO_MOVE = 0x0200
FLAG_ZERO_BOUND = 0x0400

# (name, bit, meaning), in bit order
FLAGS: tuple[tuple[str, int, str], ...] = (
    ("clamped", FLAG_CLAMPED, "x_p was outside the box and clamped to it"),
    ("no_region", FLAG_NO_REGION, "no partition or no region holds x_p"),
    ("nan_input", FLAG_NAN_INPUT, "an input was NaN or infinite"),
    ("saturated", FLAG_SATURATED, "u or a pressure request was saturated to its physical limit"),
    ("mirrored", FLAG_MIRRORED, "x_p was in the mirrored half (symmetry mapping applied)"),
    ("fallback", FLAG_FALLBACK, "the previous control was returned"),
    ("infeasible", FLAG_INFEASIBLE, "the law's u left [u_lo - tol, u_hi + tol] or was not finite"),
    ("inactive", FLAG_INACTIVE, "speed below v_min: passive, no request"),
    ("hold_expired", FLAG_HOLD_EXPIRED, "fallback held too long: previous control released to zero"),
    ("zero_move", FLAG_ZERO_MOVE, "layer 0 proved the NLP's optimum within its bound of 0: no braking"),
    ("zero_bound", FLAG_ZERO_BOUND, "the region law's braking was limited to layer 0's bound on the optimum"),
)

# 10 ticks = 200 ms at the 20 ms tick: a persistent fault (a NaN sensor, a hole in the law)
# cannot hold brake pressure longer than that.
FALLBACK_HOLD_MAX = 10

"""Fault injection on the HIL bus: a gateway between plant and ECU, and the campaign that uses it.

- :mod:`hil.faults.injector`: :class:`Fault` (one fault class, scheduled on the run's
  time axis) and :class:`Gateway` (forwards plant segment <-> ECU segment, alters
  frames while a fault is armed; floods the ECU segment);
- :mod:`hil.faults.campaign`: :class:`FaultLoop` (processes, gateway, both segments
  recorded), the cases, and their figures (detection, safe state, recovery, unsafe
  requests, lost frames). ``brakehil faults`` runs it.

The defined reactions the campaign verifies are written down in ``ecu/SAFETY.md``.
"""

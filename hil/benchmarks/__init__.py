"""Measurements reported by ``brakehil bench``: one module per topic.

Each module in :data:`BENCHMARKS` exports ``run(quick: bool) -> dict[str, float | int]``;
``brakehil bench`` runs them in order, in one process, and merges the fields.
Timings live here, never in tests.
"""

BENCHMARKS: list[str] = ["plant", "implicit", "explicit", "bus", "synth"]

"""Explicit NMPC: off-line synthesis of the piecewise-affine law and its artifact (seed Section 4).

- :mod:`ecu.explicit.artifact`: the law file (format v1), its validation and the reference evaluator;
- :mod:`ecu.explicit.polytope`, :mod:`ecu.explicit.mpqp`: H-polytopes and an exact mp-QP solver;
- :mod:`ecu.explicit.synth`: the Section 4.1 algorithm on an orthogonal k-d partition.
"""

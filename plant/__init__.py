"""High-fidelity vehicle plant: the stand-in for the seed paper's CarMaker model.

Independent of the ECU's prediction model: nothing here imports ``ecu``.
"""

"""The default tolerances of a calibration (the experiment's ``[targets]`` override them).

A module of its own, without imports, so that reading an experiment file does not load the
fitting code (scipy, scikit-learn): every command reads one.
"""

#: relative BFE error, relative bulk-density error, torque-curve NRMSE (fractions)
DEFAULT_TOLERANCES = {"bfe": 0.05, "bulk_density": 0.02, "torque_nrmse": 0.10}

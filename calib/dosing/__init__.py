"""The dosing wheel: parametric rig (geometry), deck (deck), runs (run) and the paper's analyses
(analyse)."""

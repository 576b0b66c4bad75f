"""The dosing wheel of the paper as a rig (``rig``): geometry, deck, runs, the paper's analyses,
commands."""

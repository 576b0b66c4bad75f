"""The FT4 BFE test as a rig (``rig``): geometry, deck, spec, parse, Eq. 1, the experiment file's
tables, commands."""

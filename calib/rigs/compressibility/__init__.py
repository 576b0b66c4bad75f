"""The FT4 compressibility test: a vented piston pressing the bed through normal-stress steps."""

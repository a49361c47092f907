"""Transient control of the engine: scenarios (TOML), the control-oriented model (COM) of the
dissertation's chapter 6, and (later) feed-forward maps and NMPC."""

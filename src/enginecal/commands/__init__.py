"""Typer sub-apps of the enginecal CLI, one module per stage."""

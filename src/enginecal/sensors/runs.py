"""Campaign results as training tables — moved next to the store: :mod:`enginecal.doe.results`.

Kept as a re-export for the callers that import ``enginecal.sensors.runs.read_runs``.
"""

from enginecal.doe.results import read_runs

__all__ = ["read_runs"]

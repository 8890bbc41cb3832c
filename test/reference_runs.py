"""The in-process run of a scenario, flown once per test session (a helper, not a test module).

Several tests compare with the same run (the whole paper flight with detection: 13 to 28 s on this
machine); the record is shared, so a test must not change it.
"""

from __future__ import annotations

from formation_core import batch
from formation_core.scenario import Scenario

_runs: dict[str, batch.RunRecord] = {}


def reference_run(sc: Scenario) -> batch.RunRecord:
    """``batch.run(sc)``, computed the first time this scenario (equal by its fields) is asked for."""
    key = repr(sc)
    if key not in _runs:
        _runs[key] = batch.run(sc)
    return _runs[key]

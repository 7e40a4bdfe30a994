"""Opening a run log with the scenario it was recorded with (no plotting imports)."""
from __future__ import annotations

from ..core.logs.mcap_log import LogError, read_log
from ..core.logs.runlog import series_from_log
from ..core.sim.scenario import build_scenario


def load_run(path):
    """(log, scenario, series) of a log written by this package (LogError otherwise)."""
    log = read_log(path)
    if not log.parameters:
        raise LogError(f'{path}: no fwfr_takeoff metadata (not a log of this package)')
    scenario = build_scenario(log.parameters)
    return log, scenario, series_from_log(log, scenario.model.n)

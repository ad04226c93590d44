"""The two ways a run can fail, each mapped to an exit status by the command line (SPEC §7)."""


class ConfigError(ValueError):
    """Bad input: a parameter, scene or file. The message is one line that names the bad value
    and its valid range; the command line prints it and exits with status 2."""


class SimulationError(RuntimeError):
    """The simulation itself failed (NaN, blow-up). The message carries a hint; exit status 1."""


class SortError(SimulationError):
    """A stage relied on the cell sort (SPEC §14) while it no longer held: particles moved further
    than a stage declared, moved since the sort where a gather needs the snapshot, or a level
    the P2G stencil was not built for. A bug in a stage, not in the scene (exit status 1)."""

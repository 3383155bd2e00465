"""Current tables, the exact hybrid simulator, the checks of a run against the limits, the step command."""

"""After a run: the run log, metrics (summary.json) and figures, for both the engine and recordings."""

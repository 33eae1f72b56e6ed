"""``replay score``: batch scoring of an archive (discovery, executors, results, report)."""

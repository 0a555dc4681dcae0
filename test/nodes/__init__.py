"""Node tests: one or two real node processes, talked to through their topics."""

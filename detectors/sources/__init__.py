"""Where a worker's frames come from: the simulated world or a recording, by spec."""

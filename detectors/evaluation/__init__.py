"""The paper's evaluation (Tables 1-2, the adaptive column, the monitor's confusion)."""

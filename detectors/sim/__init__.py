"""Simulation: the paper's labelled 7-action experiment and the closed-loop demo world."""

"""Fitting the knowledge base to a robot's data: detector thresholds, motion prototypes."""

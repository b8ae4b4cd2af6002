"""The robots: their contexts and decisions, the push to their workers, their saved tasks."""

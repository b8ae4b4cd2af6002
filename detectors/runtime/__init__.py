"""The detector worker: its lifecycle, and the interface of the sources that feed it."""

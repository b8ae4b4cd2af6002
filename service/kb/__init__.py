"""The knowledge base: Turtle files read, checked (SHACL, OWL) and extracted into values."""

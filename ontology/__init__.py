"""The knowledge base's ontology and the Python contract every part of slipkb shares.

The Turtle files here are the packaged knowledge base (the source of truth). Beside them, the
bottom layer of the code, which imports nothing else of slipkb and may be imported by all of it:

* :mod:`.model`: what the ontology says, as frozen Python values, and the decisions about it;
* :mod:`.errors`: the one error tree;
* :mod:`.protocol`: the messages of the push channel between the service and a worker.
"""

"""Extraction: a loaded graph read into the frozen :class:`~slipkb.ontology.model.KnowledgeBase`.

One module per part of the ontology (data types, components and sensors, perception graphs,
parameters, controllers, contexts and rankings, the conceptual space, robots), all reading
through one :class:`~.reader.Reader`; :mod:`.knowledge_base` runs them in order.
"""

from slipkb.service.kb.extract.knowledge_base import extract

__all__ = ["extract"]

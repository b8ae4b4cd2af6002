"""The decision service: the knowledge base, the rule engine, the fleet and the HTTP layer."""

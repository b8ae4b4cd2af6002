"""The rule engine: facts from the knowledge base, ASP strategies in clingo, decision tables."""

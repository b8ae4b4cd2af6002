"""What several ``slipkb serve`` processes share: a PostgreSQL store and the news between them.

One process keeps its state in embedded stores (SQLite, git, a tokens file). Replicas keep it
in one PostgreSQL database instead (``slipkb serve --store postgresql://...``), behind the same
interfaces (:class:`~slipkb.service.fleet.robot_store.RobotStore`,
:class:`~slipkb.service.kb.revisions.RevisionStore`), and tell each other what changed with
``LISTEN/NOTIFY``.
"""

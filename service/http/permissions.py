"""Who may call what: one table, (method, path template) -> rule, applied by ``auth.py``.

Rules:

* ``public`` -- anyone, no token (liveness, readiness, the API's own description, the
  operator's page and its assets: the page holds no data, it reads the API like any client);
* ``anyone`` -- any caller, with or without a token, but a token sent must be valid (who am
  I: the page asks it to know what to show);
* ``read``, ``plan``, ``edit``, ``admin`` -- a token holding that role (implied roles count:
  ``docs/security.md`` and ``service/access/roles.py``);
* ``worker-of-robot`` -- a ``worker`` token that may serve the robot of the path (bound to it,
  or bound to no robot).

A route whose path has ``{robot}`` is also refused to a token bound to other robots. Method
``WS`` is a WebSocket handshake; ``HEAD`` follows ``GET``. There are no wildcards: a new
route has no rule until one is written here, and ``create_app`` refuses to build without it.
"""

from __future__ import annotations

from typing import Final

#: Every rule a route may have.
RULES: Final = frozenset(
    {"public", "anyone", "read", "plan", "edit", "admin", "worker-of-robot"}
)

PERMISSIONS: Final[dict[tuple[str, str], str]] = {
    # The API's own description and the probes: nothing in them is secret.
    ("GET", "/openapi.json"): "public",
    ("GET", "/asyncapi.json"): "public",
    ("GET", "/docs"): "public",
    ("GET", "/docs/oauth2-redirect"): "public",
    ("GET", "/redoc"): "public",
    ("GET", "/v1/health"): "public",
    ("GET", "/v1/ready"): "public",
    ("GET", "/"): "public",
    ("GET", "/ui/{name}"): "public",
    ("GET", "/v1/whoami"): "anyone",
    # Reading the knowledge base, the fleet and what-if decisions.
    ("GET", "/v1/motion-contexts"): "read",
    ("GET", "/v1/task-contexts"): "read",
    ("GET", "/v1/detectors"): "read",
    ("GET", "/v1/controllers"): "read",
    ("GET", "/v1/strategies"): "read",
    ("POST", "/v1/decide"): "read",
    ("GET", "/v1/kb"): "read",
    ("GET", "/v1/kb/files/{path:path}"): "read",
    ("GET", "/v1/kb/revisions"): "read",
    ("GET", "/v1/kb/revisions/{number}"): "read",
    ("GET", "/v1/kb/diff"): "read",
    ("GET", "/v1/robots"): "read",
    ("GET", "/v1/robots/{robot}"): "read",
    ("GET", "/v1/robots/{robot}/events"): "read",
    ("GET", "/v1/events"): "read",
    ("GET", "/v1/replicas"): "read",
    ("GET", "/metrics"): "read",
    # What a robot does.
    ("PUT", "/v1/robots/{robot}"): "plan",
    ("DELETE", "/v1/robots/{robot}"): "plan",
    ("PUT", "/v1/robots/{robot}/task"): "plan",
    ("PUT", "/v1/robots/{robot}/motion"): "plan",
    ("DELETE", "/v1/robots/{robot}/motion"): "plan",
    # The knowledge base's content.
    ("PUT", "/v1/kb/files/{path:path}"): "edit",
    ("DELETE", "/v1/kb/files/{path:path}"): "edit",
    ("POST", "/v1/kb/changes"): "edit",
    ("POST", "/v1/kb/rollback"): "edit",
    ("POST", "/v1/kb/reload"): "edit",
    # What changes every robot at once, and who may call at all.
    ("PUT", "/v1/strategy"): "admin",
    ("GET", "/v1/tokens"): "admin",
    ("POST", "/v1/tokens/reload"): "admin",
    # The push channel.
    ("WS", "/v1/robots/{robot}/worker"): "worker-of-robot",
    # The benchmarks' baselines (mounted only with bench_routes): the framework's floor.
    ("POST", "/bench/trivial"): "public",
    ("WS", "/bench/echo"): "public",
}

#: The role a rule needs (``public`` needs none; ``worker-of-robot`` is ``worker``, per robot).
ROLE_OF: Final[dict[str, str | None]] = {
    "public": None, "anyone": None, "read": "read", "plan": "plan", "edit": "edit",
    "admin": "admin", "worker-of-robot": "worker",
}

#: What a request that matches no route needs: it would be a 404 or 405, and only a caller
#: who may read learns which paths exist.
UNROUTED: Final = "read"

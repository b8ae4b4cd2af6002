"""Roles and the principal: who is asking, and what that lets them do.

Five roles. ``plan``, ``edit`` and ``admin`` imply ``read``; ``admin`` implies ``plan`` and
``edit`` too; ``worker`` implies nothing else (a worker's token cannot read the fleet or set
tasks). A principal may be bound to robots: then a robot-scoped action is allowed only for
the robots it names.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

#: Every role, in the order the documentation lists them.
ROLES: tuple[str, ...] = ("read", "plan", "edit", "worker", "admin")

#: role -> the roles it grants (itself included).
_GRANTS: dict[str, frozenset[str]] = {
    "read": frozenset({"read"}),
    "plan": frozenset({"plan", "read"}),
    "edit": frozenset({"edit", "read"}),
    "worker": frozenset({"worker"}),
    "admin": frozenset({"admin", "plan", "edit", "read"}),
}


def granted(roles: Iterable[str]) -> frozenset[str]:
    """Every role that ``roles`` grant, implied ones included (unknown names grant nothing)."""
    out: set[str] = set()
    for role in roles:
        out |= _GRANTS.get(role, frozenset())
    return frozenset(out)


@dataclass(frozen=True)
class Principal:
    """Who makes a request.

    Attributes:
        subject: the name the token was issued to (the author of a knowledge-base revision).
        roles: the roles as issued (implied ones are worked out by :meth:`may`).
        robots: the robots a robot-scoped action may concern; None = not bound to robots.
        token_id: the token's id; None for :data:`LOCAL`, the principal of a service that has
            no tokens configured (it listens on loopback only, and everyone local may do
            everything), and for an anonymous caller.
        anonymous: a caller without a token on a service with tokens (:func:`anonymous`).
    """

    subject: str
    roles: frozenset[str]
    robots: frozenset[str] | None
    token_id: str | None
    anonymous: bool = False

    def __post_init__(self) -> None:
        # Worked out once per token, not on every request.
        object.__setattr__(self, "_granted", granted(self.roles))

    @property
    def local(self) -> bool:
        return self.token_id is None and not self.anonymous

    def may(self, role: str, robot: str | None = None) -> bool:
        """Whether this principal holds ``role`` (directly or implied), for ``robot`` if given."""
        if role not in self._granted:  # type: ignore[attr-defined]
            return False
        return robot is None or self.robots is None or robot in self.robots

    def registers(self, robot: str) -> bool:
        """Whether a worker connecting with this principal registers ``robot`` when the fleet
        does not know it yet: locally (no tokens), or with a worker token bound to it. An
        unbound worker token serves registered robots only, so it cannot grow the fleet."""
        return self.local or (
            "worker" in self.roles and self.robots is not None and robot in self.robots
        )


#: The principal of a service without tokens: may do everything, on every robot.
LOCAL = Principal("local", frozenset({"admin", "worker"}), None, None)


def anonymous(read: bool) -> Principal:
    """A caller without a token on a service with tokens: may read when the service allows
    anonymous reading (``--anonymous-read``), else nothing."""
    return Principal("anonymous", frozenset({"read"} if read else ()), None, None, anonymous=True)

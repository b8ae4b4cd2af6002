"""Settings of the HTTP service, from keyword arguments or ``SLIPKB_*`` environment variables."""

from __future__ import annotations

import re
from pathlib import Path

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

#: An origin as browsers send it: scheme, host and an optional port; no path, no trailing slash.
_ORIGIN = re.compile(r"https?://[A-Za-z0-9.\-\[\]:]+")


class Settings(BaseSettings):
    """How ``slipkb serve`` runs (``SLIPKB_PORT=9000``, ``SLIPKB_KB_DIR=./my_kb``, ...)."""

    model_config = SettingsConfigDict(env_prefix="SLIPKB_", extra="ignore")

    host: str = Field(default="127.0.0.1", description="address to listen on")
    port: int = Field(default=8000, ge=0, le=65535, description="TCP port (0 = any free one)")
    kb_dir: Path | None = Field(
        default=None, description="knowledge-base directory (ontology/ and rules/); None = packaged"
    )
    kb_history: bool = Field(
        default=True,
        description="keep kb_dir's revisions in git (kb_dir/.git) and accept edits over HTTP; "
        "false serves kb_dir read-only, reloaded by POST /v1/kb/reload",
    )
    watch: bool = Field(
        default=False, description="pick up files edited by hand in kb_dir (through the gate)"
    )
    watch_seconds: float = Field(
        default=1.0, gt=0, le=3600, description="how often --watch looks at kb_dir"
    )
    owl_check: bool | None = Field(
        default=None,
        description="run HermiT's OWL check on every edit; None = when java is on PATH",
    )
    gate_process: bool = Field(
        default=True,
        description="check edits in a child process, so decisions stay fast meanwhile; "
        "false: in a thread of the service",
    )
    max_file_bytes: int = Field(
        default=4 * 1024 * 1024, ge=1,
        description="larger knowledge-base files (PUT /v1/kb/files/...) get 413, and are not "
        "read from kb_dir (a load or reload with one is refused, naming it)",
    )
    max_kb_files: int = Field(
        default=512, ge=1,
        description="most files of one kind read from kb_dir (ontology/*.ttl, rules/*.lp); "
        "a knowledge base with more is refused",
    )
    sandbox_wall_seconds: float = Field(
        default=30.0, gt=0, le=3600,
        description="wall-clock seconds one check of an edit or reload may take in the "
        "sandbox (a child process, killed and replaced when over)",
    )
    sandbox_cpu_seconds: float = Field(
        default=30.0, gt=0, le=3600,
        description="CPU seconds one check in the sandbox may use (RLIMIT_CPU per check)",
    )
    sandbox_memory_bytes: int = Field(
        default=4 * 1024**3, ge=256 * 1024**2,
        description="address space of the sandbox's child (RLIMIT_AS), in bytes; HermiT's "
        "Java process inherits it and needs about 3 GiB",
    )
    strategy: str | None = Field(
        default=None,
        description="selection strategy at start-up; None = the knowledge base's default",
    )
    state_file: Path | None = Field(
        default=None,
        description="keep the registered robots and their tasks in this SQLite database, so a "
        "restart remembers them (a name ending in .json: the JSON task file of earlier "
        "versions, imported once into the same name ending in .sqlite3); None = in memory",
    )
    store: str | None = Field(
        default=None,
        description="a PostgreSQL database (postgresql://user@host:port/db) that keeps the "
        "robots, the knowledge base's revisions and the strategy, shared by every replica "
        "started with the same store; None = the embedded stores of one process (state_file, "
        "kb_dir/.git)",
    )
    replica: str | None = Field(
        default=None, pattern=r"^[A-Za-z0-9_.:-]{1,64}$",
        description="this replica's name among those sharing the store (shown with each "
        "robot whose worker it holds); None = HOST-PORT",
    )
    max_robots: int = Field(
        default=10_000,
        ge=1,
        description="robots registered at once; registering one more is refused with 409",
    )
    hello_timeout_seconds: float = Field(
        default=5.0,
        gt=0,
        le=3600,
        description="a worker connection that has not said hello this long is closed (4008)",
    )
    max_body_bytes: int = Field(
        default=64 * 1024, ge=1, description="larger request bodies get 413"
    )
    event_queue_size: int = Field(
        default=256, ge=1, description="events buffered per subscriber before the oldest go"
    )
    max_event_streams: int = Field(
        default=1024,
        ge=1,
        description="event streams (a robot's or the fleet's) open at once; more are refused "
        "with 503",
    )
    heartbeat_seconds: float = Field(
        default=15.0, gt=0, description="server-sent-event heartbeat interval"
    )
    rules_timeout: float = Field(
        default=20.0,
        gt=0,
        le=3600,
        description="seconds one clingo run of the rules may take (grounding and solving)",
    )
    full_table: int = Field(
        default=20_000,
        ge=0,
        description="(scenario, detector) pairs up to which a strategy's whole decision table "
        "is compiled when first used; above, scenarios are answered when first asked",
    )
    decision_cache_size: int = Field(
        default=65_536, ge=1, description="decisions kept per strategy when answered on demand"
    )
    tokens_file: Path | None = Field(
        default=None,
        description="the tokens file (slipkb token add); None = no tokens: the service listens "
        "on loopback only and every local caller may do everything",
    )
    tokens_in_store: bool = Field(
        default=False,
        description="take the tokens from the shared store (slipkb token add --store URL), "
        "so every replica has the same ones and a removed token is refused by all at once; "
        "needs store, and replaces tokens_file",
    )
    rate_limit: float = Field(
        default=100.0, gt=0, le=1e6,
        description="requests per second a token may make on average (a token's own rate "
        "overrides it); over it: 429 with Retry-After",
    )
    rate_burst: int = Field(
        default=200, ge=1, le=1_000_000, description="requests a token may make at once"
    )
    allowed_origins: list[str] = Field(
        default_factory=list,
        description="browser origins (https://host:port) allowed to write and to open the "
        "worker channel, and answered with CORS headers; empty = none (a JSON list from "
        "SLIPKB_ALLOWED_ORIGINS)",
    )
    allowed_hosts: list[str] | None = Field(
        default=None,
        description="the Host names the service answers to (a guard against DNS rebinding); "
        "None = any; `slipkb serve` without tokens sets the loopback names",
    )
    anonymous_read: bool = Field(
        default=False,
        description="with tokens: callers without a token may read (the fleet, decisions, "
        "the knowledge base and its history), nothing more",
    )
    bench_routes: bool = Field(
        default=False,
        description="mount POST /bench/trivial and WS /bench/echo, the benchmarks' baselines",
    )

    @field_validator("store")
    @classmethod
    def _store(cls, store: str | None) -> str | None:
        if store is not None and not store.startswith(("postgresql://", "postgres://")):
            raise ValueError(
                "the shared store must be a PostgreSQL URL (postgresql://user@host:port/db); "
                "without --store the service keeps its state in embedded stores"
            )
        return store

    @model_validator(mode="after")
    def _tokens_in_store(self) -> Settings:
        # Said, not guessed: tokens switched on by whatever a store holds would surprise both
        # ways (a replica suddenly refusing everyone, or one open while others are not).
        if self.tokens_in_store and self.store is None:
            raise ValueError("tokens_in_store takes the tokens from the shared store: give "
                             "store (postgresql://...) too, or use tokens_file")
        if self.tokens_in_store and self.tokens_file is not None:
            raise ValueError("tokens_file and tokens_in_store both say where the tokens are: "
                             "give one")
        return self

    @field_validator("allowed_origins")
    @classmethod
    def _origins(cls, origins: list[str]) -> list[str]:
        for origin in origins:
            if not _ORIGIN.fullmatch(origin):
                raise ValueError(
                    f"{origin!r} is not an origin: expected scheme://host[:port] as a browser "
                    "sends it (https://ops.example:8443), without a path or a trailing slash"
                )
        return origins

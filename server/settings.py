"""The server's settings, read once from the environment (prefix `VOYAGEUR_`)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared.errors import ConfigError
from shared.planning.problem import MAX_STOCHASTIC_EDGES, MAX_TARGETS

__all__ = ["EARTH_SEARCH_URL", "Settings", "get_settings"]

EARTH_SEARCH_URL = "https://earth-search.aws.element84.com/v1"


class Settings(BaseSettings):
    """Everything `voyageur server serve` reads; each field is `VOYAGEUR_<NAME>` in the
    environment."""

    model_config = SettingsConfigDict(env_prefix="VOYAGEUR_", extra="ignore")

    data_dir: Path = Field(default=Path("~/.local/share/voyageur"))
    database_url: str | None = Field(
        default=None, description="SQLAlchemy URL; default SQLite in the data directory"
    )
    database_password_file: Path | None = Field(
        default=None,
        description="a file holding the database password (a Docker secret), put into the "
        "URL at start, so the password is in no environment or compose file",
    )
    public_read: bool = Field(default=False, description="reads need no token")
    workers: int = Field(default=2, ge=0, description="local job processes; 0 runs none")
    dask_scheduler: str | None = Field(default=None, description="tcp://HOST:PORT")
    warm_job_process: bool = Field(
        default=True,
        description="keep one local job process started, its imports done, for the next job: "
        "a planning click starts in milliseconds instead of about 2 s",
    )
    job_lease_s: float = Field(default=20.0, gt=0, description="a running job's lease")
    job_poll_s: float = Field(default=0.5, gt=0)
    max_request_bytes: int = Field(default=5_000_000, gt=0)
    max_concurrent_requests: int = Field(
        default=16,
        ge=1,
        le=256,
        description="API requests one server process runs at once; the rest queue, each "
        "route family in turn (the database pool holds this many and the streams' share)",
    )
    max_waiting_requests: int = Field(
        default=4000, ge=0, description="requests that may queue; past it a 503 at once"
    )
    max_queue_wait_s: float = Field(
        default=2.0, gt=0, le=60, description="a request not started within this gets a 503"
    )
    stream_database_slots: int = Field(
        default=4,
        ge=1,
        le=64,
        description="database reads all live streams of a process may run at once",
    )
    max_targets: int = Field(default=MAX_TARGETS, ge=1, le=MAX_TARGETS)
    max_stochastic_edges: int = Field(default=MAX_STOCHASTIC_EDGES, ge=0, le=MAX_STOCHASTIC_EDGES)
    catalog_roots: list[Path] = Field(
        default_factory=list,
        description="folders whose static STAC catalogues lake jobs may read (JSON list); "
        "the data directory's catalogs/ folder is always allowed",
    )
    stac_urls: list[str] = Field(
        default_factory=lambda: [EARTH_SEARCH_URL],
        description="the STAC APIs imagery jobs may search (JSON list); a request naming "
        "another is refused before any connection is made",
    )
    zenoh_listen: list[str] = Field(
        default_factory=list, description='Zenoh endpoints to listen on, e.g. ["tcp/0.0.0.0:7447"]'
    )
    zenoh_connect: list[str] = Field(
        default_factory=list, description="Zenoh endpoints to connect to (a boat's hub)"
    )
    zenoh_mode: str = Field(default="peer", pattern="^(peer|client|router)$")
    zenoh_tls_dir: Path | None = Field(
        default=None,
        description="the boat's keys (`voyageur onboard keys`): the server then joins the "
        "boat's network over TLS as `server`, watching and sending signed commands only",
    )
    max_study_instances: int = Field(default=5000, ge=1)
    max_study_lakes: int = Field(default=2000, ge=1, description="the most lakes in a study")
    max_job_seconds: float = Field(
        default=3600.0,
        gt=0,
        description="every job's time limit: the one asked for, at most this; this when none",
    )
    max_job_processes: int = Field(
        default=2, ge=1, le=64, description="the most processes one job (a study) may use"
    )
    max_instance_seconds: float = Field(
        default=60.0, gt=0, description="the most a study may give the solver per instance"
    )
    web_dir: Path = Field(
        default=Path(__file__).resolve().parent.parent / "web",
        description="the web map's folder (index.html, src/, node_modules/)",
    )
    tile_url: str | None = Field(
        default=None,
        description="an online base map, e.g. https://tile.openstreetmap.org/{z}/{x}/{y}.png; "
        "none by default, so the map works offline",
    )
    tile_attribution: str = Field(default="", max_length=500)
    prior_strength: float = Field(
        default=4.0,
        gt=0,
        description="what the satellite's estimate of a passage weighs against the boats' "
        "observations of it, in observations (the Beta prior's strength)",
    )
    passage_match_m: float = Field(
        default=30.0,
        gt=0,
        description="an observation belongs to a passage of a later lake graph when it lies "
        "this close to the middle of the passage's waterway (metres)",
    )

    @property
    def database_connections(self) -> int:
        """The pool one API process needs: every running request, the streams' reads, and a
        few for the Zenoh bridge and start-up."""
        return self.max_concurrent_requests + self.stream_database_slots + 4

    @property
    def resolved_data_dir(self) -> Path:
        return self.data_dir.expanduser()

    @property
    def allowed_catalog_roots(self) -> list[Path]:
        return [
            self.resolved_data_dir / "catalogs",
            *(p.expanduser().resolve() for p in self.catalog_roots),
        ]

    @property
    def resolved_database_url(self) -> str:
        url = self.database_url or f"sqlite:///{self.resolved_data_dir / 'voyageur.db'}"
        if self.database_password_file is None:
            return url
        from sqlalchemy.engine import make_url

        try:
            password = self.database_password_file.read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise ConfigError(
                f"VOYAGEUR_DATABASE_PASSWORD_FILE {self.database_password_file}: cannot read "
                f"it ({exc.strerror})"
            ) from None
        return make_url(url).set(password=password).render_as_string(hide_password=False)


@lru_cache
def get_settings() -> Settings:
    return Settings()

"""Service settings: one pydantic-settings class, environment prefix ``TO2CAD_``.

Unset ``TO2CAD_DATABASE_URL`` / ``TO2CAD_BROKER_URL`` select the embedded
defaults: a SQLite ledger and kombu's filesystem transport, both inside
``TO2CAD_DATA_DIR`` (default ``./data``, resolved against the working
directory at start-up). Unsafe values are refused when the settings are built,
so a misconfigured process dies at start-up rather than mid-job.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from jobs.tasks import DEFAULT_QUEUE

EMBEDDED_BROKER_SCHEME = "filesystem://"


class Settings(BaseSettings):
    """Every tunable of the API, the worker and the CLI."""

    model_config = SettingsConfigDict(env_prefix="TO2CAD_", extra="ignore", frozen=True)

    data_dir: Path = Field(default=Path("./data"), description="Ledger, broker and artifacts.")
    database_url: str | None = Field(default=None, description="Unset: SQLite in data_dir.")
    broker_url: str | None = Field(default=None, description="Unset: filesystem broker.")
    # -- where inputs and artifacts live (docs/architecture.md, "Storage")
    storage_url: str | None = Field(
        default=None, pattern=r"^s3://[a-z0-9][a-z0-9.-]{1,61}[a-z0-9](/[A-Za-z0-9_.\-/]*)?$",
        description="s3://bucket/prefix (an S3-compatible object store); unset: data_dir/jobs.")
    s3_endpoint_url: str | None = Field(default=None, pattern=r"^https?://",
                                        description="Unset: AWS's own endpoint.")
    s3_public_endpoint_url: str | None = Field(
        default=None, pattern=r"^https?://",
        description="Endpoint in presigned download URLs, as clients reach it; "
                    "unset: s3_endpoint_url.")
    s3_region: str = Field(default="us-east-1", pattern=r"^[a-z0-9-]{1,32}$")
    s3_access_key_id: str | None = Field(default=None,
                                         description="Unset: boto3's credential chain.")
    s3_secret_access_key: SecretStr | None = Field(default=None)
    s3_addressing_style: Literal["auto", "path", "virtual"] = "auto"
    s3_presign_downloads: bool = Field(
        default=False, description="Redirect downloads to presigned URLs (else streamed).")
    s3_presign_expiry_s: int = Field(default=900, ge=10, le=7 * 86_400)
    s3_max_attempts: int = Field(default=5, ge=1, le=20,
                                 description="Tries per S3 request (backoff between).")
    max_upload_mb: float = Field(default=200, gt=0, le=4096)
    max_triangles: int = Field(default=5_000_000, ge=1, le=100_000_000)
    max_concurrent_validations: int = Field(
        default=2, ge=0, le=64, description="Uploads one API process validates at once; 0: no cap.")
    validation_wait_s: float = Field(
        default=5.0, ge=0, le=600, description="Wait for a validation slot before a 429.")
    task_soft_time_limit_s: float = Field(default=1800, gt=0)
    task_hard_time_limit_s: float = Field(default=1900, gt=0)
    broker_visibility_timeout_s: float = Field(default=2400, gt=0)
    task_max_retries: int = Field(default=5, ge=0, le=50)
    task_retry_backoff_s: float = Field(default=2.0, gt=0, le=600)
    queue_name: str = Field(default=DEFAULT_QUEUE, pattern=r"^[A-Za-z0-9_.-]{1,64}$")
    broker_polling_interval_s: float = Field(default=0.5, gt=0, le=10)
    sse_poll_interval_s: float = Field(default=0.5, gt=0, le=10)
    log_level: str = Field(default="INFO", pattern=r"^(DEBUG|INFO|WARNING|ERROR|CRITICAL)$")
    # -- tenants and limits (docs/architecture.md, "Keys, tenants, limits")
    require_auth: bool = Field(default=False, description="Keys required even if none exist.")
    rate_limit_requests: int = Field(default=600, ge=0, description="Per key and window; 0: off.")
    rate_limit_window_s: int = Field(default=60, ge=1, le=86_400)
    key_cache_s: float = Field(
        default=2.0, ge=0, le=300,
        description="Seconds an API process keeps a key's record (a status poll then costs "
                    "no key query); a revocation holds on every process within this. 0: off.")
    max_active_jobs_per_tenant: int = Field(default=50, ge=0, description="0: unlimited.")
    idempotency_ttl_s: float = Field(default=86_400, gt=0)
    # -- webhooks
    public_url: str | None = Field(default=None, pattern=r"^https?://",
                                   description="Base of URLs in webhook bodies.")
    webhook_secret: str | None = Field(default=None, min_length=16,
                                       description="HMAC-SHA256 key; unset: no callbacks.")
    webhook_allow_private: bool = Field(default=False,
                                        description="Allow loopback/private callback targets.")
    webhook_max_attempts: int = Field(default=6, ge=1, le=20)
    webhook_backoff_s: float = Field(default=2.0, gt=0, le=3600)
    webhook_timeout_s: float = Field(default=10.0, gt=0, le=120)
    # -- heartbeats, watchdog, memory ceiling
    heartbeat_timeout_s: float | None = Field(
        default=None, gt=0, description="Unset: min(120 s, half the visibility timeout).")
    heartbeat_interval_s: float | None = Field(
        default=None, gt=0, le=600, description="Unset: a sixth of the heartbeat timeout.")
    watchdog_interval_s: float = Field(default=15.0, gt=0, le=3600)
    watchdog_max_requeues: int = Field(default=3, ge=0, le=100)
    task_memory_limit_mb: int | None = Field(default=None, ge=64,
                                             description="RLIMIT_AS of a task; unset: none.")
    # -- supervision of the pool children (worker.supervision)
    stage_timeout_s: float = Field(
        default=600, gt=0, description="A stage reporting no progress this long fails the "
        "job stage_timeout (its pool process is killed).")
    stage_timeouts_s: dict[str, float] = Field(
        default_factory=dict, description='Per-stage budgets, e.g. {"export": 900} (JSON); '
        "stages not named get stage_timeout_s.")
    cancel_grace_s: float = Field(
        default=5.0, gt=0, le=300, description="From a job's cancel (or failure) to SIGKILL of "
        "the pool process still running it after SIGTERM.")
    supervise_interval_s: float = Field(default=1.0, gt=0, le=60)

    @field_validator("data_dir")
    @classmethod
    def _absolute_data_dir(cls, value: Path) -> Path:
        value = value.expanduser().resolve()
        if value == Path(value.anchor):
            raise ValueError("TO2CAD_DATA_DIR must not be the filesystem root")
        return value

    @field_validator("database_url", "broker_url", "webhook_secret", "task_memory_limit_mb",
                     "public_url", "heartbeat_timeout_s", "heartbeat_interval_s",
                     "storage_url", "s3_endpoint_url", "s3_public_endpoint_url",
                     "s3_access_key_id", "s3_secret_access_key", mode="before")
    @classmethod
    def _blank_is_unset(cls, value: Any) -> Any:
        if isinstance(value, str) and not value.strip():
            return None
        return value

    @field_validator("database_url")
    @classmethod
    def _known_database(cls, value: str | None) -> str | None:
        if value is not None and not value.startswith(("sqlite", "postgresql")):
            raise ValueError("TO2CAD_DATABASE_URL must be a sqlite:// or postgresql:// URL")
        return value

    @field_validator("broker_url")
    @classmethod
    def _known_broker(cls, value: str | None) -> str | None:
        if value is not None and not value.startswith(("redis://", "rediss://", "filesystem://")):
            raise ValueError("TO2CAD_BROKER_URL must be a redis://, rediss:// or filesystem:// URL")
        return value

    @model_validator(mode="after")
    def _time_limits_are_ordered(self) -> Settings:
        if self.task_soft_time_limit_s >= self.task_hard_time_limit_s:
            raise ValueError("TO2CAD_TASK_SOFT_TIME_LIMIT_S must be below the hard limit")
        if self.broker_visibility_timeout_s <= self.task_hard_time_limit_s:
            # Otherwise Redis re-delivers a task that is still legitimately running.
            raise ValueError(
                "TO2CAD_BROKER_VISIBILITY_TIMEOUT_S must be longer than the hard time limit"
            )
        if self.stale_after_s <= 2 * self.heartbeat_every_s:
            raise ValueError("TO2CAD_HEARTBEAT_TIMEOUT_S must exceed twice the heartbeat interval")
        if self.stale_after_s >= self.broker_visibility_timeout_s:
            # A message re-delivered after its worker died must find the heartbeat stale.
            raise ValueError(
                "TO2CAD_HEARTBEAT_TIMEOUT_S must be shorter than the broker visibility timeout")
        return self

    @model_validator(mode="after")
    def _s3_credentials_are_paired(self) -> Settings:
        if (self.s3_access_key_id is None) != (self.s3_secret_access_key is None):
            raise ValueError("TO2CAD_S3_ACCESS_KEY_ID and TO2CAD_S3_SECRET_ACCESS_KEY go "
                             "together (set both, or neither for boto3's credential chain)")
        if self.storage_url is not None and ".." in self.storage_url:
            raise ValueError("TO2CAD_STORAGE_URL must not contain '..'")
        return self

    @field_validator("stage_timeouts_s")
    @classmethod
    def _positive_stage_budgets(cls, value: dict[str, float]) -> dict[str, float]:
        bad = {stage: s for stage, s in value.items() if not s > 0}
        if bad:
            raise ValueError(f"TO2CAD_STAGE_TIMEOUTS_S must be positive seconds: {bad}")
        return value

    # -- derived values ---------------------------------------------------

    def stage_budget_s(self, stage: str | None) -> float:
        """Seconds a stage (top-level name, ``"export"``) may go without a progress report."""
        return self.stage_timeouts_s.get(stage or "", self.stage_timeout_s)

    @property
    def stale_after_s(self) -> float:
        """Heartbeat age after which a running job counts as abandoned."""
        if self.heartbeat_timeout_s is not None:
            return self.heartbeat_timeout_s
        return min(120.0, self.broker_visibility_timeout_s / 2)

    @property
    def heartbeat_every_s(self) -> float:
        return self.heartbeat_interval_s or self.stale_after_s / 6

    @property
    def max_upload_bytes(self) -> int:
        return int(self.max_upload_mb * 1024 * 1024)

    @property
    def effective_database_url(self) -> str:
        return self.database_url or f"sqlite:///{self.data_dir / 'to2cad.sqlite3'}"

    @property
    def is_embedded_broker(self) -> bool:
        return self.broker_url is None or self.broker_url.startswith("filesystem://")

    @property
    def effective_broker_url(self) -> str:
        return self.broker_url or EMBEDDED_BROKER_SCHEME

    @property
    def broker_dir(self) -> Path:
        return self.data_dir / "broker"

    @property
    def storage_dir(self) -> Path:
        """The local storage folder (used when ``storage_url`` is unset)."""
        return self.data_dir / "jobs"

    @property
    def s3_bucket_and_prefix(self) -> tuple[str, str]:
        """``storage_url`` split into the bucket and a key prefix ending in ``/`` (or "")."""
        if self.storage_url is None:
            raise ValueError("TO2CAD_STORAGE_URL is not set")
        bucket, _, prefix = self.storage_url.removeprefix("s3://").partition("/")
        prefix = prefix.strip("/")
        return bucket, f"{prefix}/" if prefix else ""

    @property
    def upload_tmp_dir(self) -> Path:
        return self.data_dir / "tmp"

    @property
    def upload_owners_dir(self) -> Path:
        """Lock files of the API processes owning parts in ``upload_tmp_dir`` (app.staging)."""
        return self.data_dir / "uploaders"

    def broker_transport_options(self) -> dict[str, Any]:
        """Options for kombu: the visibility timeout, plus folders for the embedded broker."""
        options: dict[str, Any] = {"visibility_timeout": self.broker_visibility_timeout_s}
        if not self.is_embedded_broker:
            # Redis: sweep for messages of dead workers every few seconds, not every ~100 s
            # (kombu's default is interval 10 s x throttle 10).
            options.update(
                unacked_restore_interval=max(1, min(10, int(self.broker_visibility_timeout_s / 5))),
                unacked_restore_throttle=1,
            )
        else:
            queue_dir = self.broker_dir / "queue"
            options.update(
                data_folder_in=str(queue_dir),
                data_folder_out=str(queue_dir),
                processed_folder=str(self.broker_dir / "processed"),
                control_folder=str(self.broker_dir / "control"),
                store_processed=False,
                polling_interval=self.broker_polling_interval_s,
            )
        return options

    def ensure_directories(self) -> None:
        """Create the data directory tree (idempotent)."""
        folders = [self.data_dir, self.upload_tmp_dir, self.upload_owners_dir]
        if self.storage_url is None:
            folders.append(self.storage_dir)
        for folder in folders:
            folder.mkdir(parents=True, exist_ok=True)
        if self.is_embedded_broker:
            for name in ("queue", "processed", "control"):
                (self.broker_dir / name).mkdir(parents=True, exist_ok=True)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings, read once from the environment."""
    return Settings()

"""One boat's configuration in one YAML file (`voyageur onboard run --config boat.yaml`):
its name and hull, where its position comes from (the autopilot over MAVLink, or a GPS's
NMEA), its battery, its sensors, its Zenoh endpoints and keys, the executor's overrides and
where it keeps state and logs. Checked as a whole when read: a mistake is named with its
place in the file (`autopilot.endpoint: ...`), before anything opens a port.

```yaml
boat: ASV-1
hull: {length_m: 1.3, width_m: 0.9}
autopilot: {endpoint: /dev/ttyACM0, baud: 115200, key_file: /etc/voyageur/mavlink.key}
battery: {capacity_wh: 250, wh_per_km: 15}
sensors: {camera: "0", ping360: "udp:192.168.2.2:12345", ping1d: /dev/ttyUSB1}
zenoh: {listen: ["tcp/0.0.0.0:7447"], tls_dir: /etc/voyageur/tls}
executor: {sample_hold_s: 60}
state_dir: /var/lib/voyageur
log_dir: /var/log/voyageur
```
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shared.errors import ConfigError
from shared.messages import ExecutorParameters

__all__ = [
    "AutopilotConfig",
    "BatteryConfig",
    "BoatConfig",
    "GpsConfig",
    "HullConfig",
    "SensorsConfig",
    "ServerConfig",
    "ZenohConfig",
    "load_config",
]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class HullConfig(_Section):
    length_m: float = Field(1.3, gt=0, le=20)
    width_m: float = Field(0.9, gt=0, le=10)


class AutopilotConfig(_Section):
    endpoint: str = Field(description="/dev/ttyACM0, udpin:0.0.0.0:14550, udpout:HOST:PORT")
    baud: int = Field(115200, gt=0)
    key_file: Path | None = Field(None, description="the MAVLink 2 signing passphrase")
    timeout_s: float = Field(3.0, gt=0, description="no heartbeat this long: lost")


class GpsConfig(_Section):
    port: str = Field(description="udp:HOST:PORT or /dev/ttyUSB0[:BAUD], NMEA 0183")


class BatteryConfig(_Section):
    capacity_wh: float = Field(gt=0)
    wh_per_km: float = Field(15.0, gt=0, description="at cruise")
    reserve_percent: float = Field(15.0, ge=0, lt=100, description="never planned for use")


class SensorsConfig(_Section):
    camera: str | None = Field(None, description="an OpenCV source: an index or a URL")
    ping360: str | None = Field(None, description="udp:HOST:PORT or a serial port")
    ping1d: str | None = None


class ZenohConfig(_Section):
    listen: list[str] = Field(default_factory=list)
    connect: list[str] = Field(default_factory=list)
    mode: str = Field("router", pattern="^(peer|client|router)$")
    tls_dir: Path | None = None


class ServerConfig(_Section):
    url: str
    token_file: Path = Field(description="a file holding the boat's token")


class BoatConfig(_Section):
    boat: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    hull: HullConfig = Field(default_factory=HullConfig)
    autopilot: AutopilotConfig | None = None
    gps: GpsConfig | None = None
    battery: BatteryConfig | None = None
    sensors: SensorsConfig = Field(default_factory=SensorsConfig)
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)
    server: ServerConfig | None = None
    command_key: str | None = Field(None, description="the server's Ed25519 public key")
    executor: dict[str, Any] = Field(default_factory=dict, description="ExecutorParameters")
    origin: tuple[float, float] | None = Field(None, description="for packages in metres")
    state_dir: Path = Path("/var/lib/voyageur")
    log_dir: Path | None = None
    min_free_log_mb: float = Field(500.0, ge=0, description="preflight: free space for logs")

    @model_validator(mode="after")
    def _one_position_source(self) -> BoatConfig:
        if (self.autopilot is None) == (self.gps is None):
            raise ValueError(
                "give the boat's position source: an autopilot section (MAVLink) or a gps "
                "section (NMEA), one of them"
            )
        unknown = set(self.executor) - set(ExecutorParameters.model_fields)
        if unknown:
            raise ValueError(
                f"executor: no parameter {', '.join(sorted(unknown))}; the parameters are "
                f"{', '.join(ExecutorParameters.model_fields)}"
            )
        return self

    def signing_passphrase(self) -> str | None:
        if self.autopilot is None or self.autopilot.key_file is None:
            return None
        return _read(self.autopilot.key_file, "autopilot.key_file")

    def server_token(self) -> str | None:
        return None if self.server is None else _read(self.server.token_file, "server.token_file")


def _read(path: Path, where: str) -> str:
    try:
        return path.read_text(encoding="utf-8").strip()
    except OSError as exc:
        raise ConfigError(f"{where} {path}: {exc.strerror}") from None


def load_config(path: Path) -> BoatConfig:
    """The boat's configuration, checked; `ConfigError` names the file, the place in it and
    what is wrong."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping (boat: ..., autopilot: ...) at the top")
    try:
        return BoatConfig.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "the file"
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        raise ConfigError(f"{path}: {where}: {first['msg']}{more}") from None

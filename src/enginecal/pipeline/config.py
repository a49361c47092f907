"""Run configurations of ``enginecal run``: the stages' settings as data (``run.toml``).

A run configuration is a preset (``quick`` or ``full``, bundled in ``pipeline/presets/``) with
a user's ``run.toml`` laid over it, the way pvlib's ModelChain presets and PyBaMM's parameter
sets are overridden: the user's file names only what it changes. Every table and key is
validated (unknown keys refused), and a problem is one line naming the key, the value and
what is allowed (docs/conventions.md, "Errors").

>>> cfg = load_run_config(preset="quick")
>>> cfg.preset, cfg.maps.objective
('quick', 'both')
>>> load_run_config(preset="fast")
Traceback (most recent call last):
...
enginecal.errors.EnginecalError: --preset: 'fast': quick or full
"""

from __future__ import annotations

import hashlib
import json
import os
import tomllib
from importlib import resources
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from enginecal.errors import bad, first_error

__all__ = ["PRESETS", "RunConfig", "config_hash", "load_run_config"]

PRESETS = ("quick", "full")
"""The bundled presets (``pipeline/presets/<name>.toml``)."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CampaignSize(_Section):
    """One sampled campaign: rows of the plan's Latin hypercube and its seed."""

    n: int = Field(gt=0, le=100_000)
    seed: int = Field(ge=0)


class CampaignsConfig(_Section):
    """The steady campaigns on the high-fidelity engine (plans of ``doe/plans``)."""

    reuse_bundled: bool = True
    """Reuse the bundled campaigns (and the models built on them) when the engine's spec hash
    is the one they were run for; otherwise run the campaigns below."""
    timeout_s: float = Field(400.0, gt=0)
    maf_reference: CampaignSize
    maf_reference2: CampaignSize
    maf: CampaignSize
    burn: CampaignSize
    calibration: CampaignSize


class StabilityConfig(_Section):
    """The 84-cycle stability collection (chapter 4) and its COV regression."""

    reuse_bundled: bool = True
    n_per_cmv: int = Field(gt=3, le=1000)
    cycles: int = Field(ge=10, le=1000)
    seed: int = Field(0, ge=0)


class EngineConfig(_Section):
    """Chapter 2 on the user's engine: combustion-model figures, full load, a test cell."""

    full_load_rpm: str = "1000:6000:500"
    """Speeds of the WOT / MBT full-load curve [rev/min] (start:stop:step or a list); the maps
    stage takes its full load from this curve."""
    test_cell_cycles: int = Field(84, ge=10, le=1000)


class NetworkConfig(_Section):
    """Settings of a network structure search (Levenberg–Marquardt, §3.5)."""

    start: int = Field(4, ge=1, le=64)
    max_hidden: int = Field(20, ge=1, le=64)
    n_restarts: int = Field(3, ge=1, le=20)
    seed: int = Field(0, ge=0)


class BurnCascadeConfig(NetworkConfig):
    """A structure search whose burn-duration network is a cascade (the sensors of chapter 3,
    the inverse networks of §5.3): its search grows a committee of ``burn_members`` networks
    up to ``burn_max_hidden`` neurons per layer (docs/design.md §6.4)."""

    burn_members: int = Field(6, ge=1, le=32)
    burn_max_hidden: int = Field(12, ge=1, le=64)
    burn_state_members: int = Field(1, ge=1, le=16)
    """Networks averaged per state of the cascade (the residual fraction, and the MAP of the
    inverse network)."""
    burn_epochs: int = Field(300, ge=1, le=5000)
    """LM epochs of every network of the cascade (the bundled sensor: 4 state networks,
    1000 epochs, enginecal.sensors.burn.CASCADE_SETTINGS; the bundled inverse network: 1
    and 300)."""


class MapsConfig(_Section):
    """Chapter 5: set-point maps over speed × BMEP and their export."""

    rpm: str = "1000:6000:250"
    bmep_kpa: str = "50:850:50"
    objective: Literal["fuel", "fuel+stability", "both"] = "both"
    w_ratio: float | Literal["auto"] = "auto"
    cov_limit_pct: float = Field(3.0, gt=0, le=100)
    stability: Literal["weighted", "constrained"] = "weighted"
    smooth: bool = True
    n_candidates: int = Field(256, ge=8, le=100_000)
    seed: int = Field(0, ge=0)
    export: list[Literal["dcm", "cdfx", "csv"]] = ["dcm", "cdfx", "csv"]

    @field_validator("w_ratio")
    @classmethod
    def _ratio(cls, v):
        if v != "auto" and not (v >= 0):
            raise ValueError("auto or a number >= 0")
        return v


class ComConfig(_Section):
    """Chapter 6: the control-oriented model fitted to the high-fidelity engine."""

    reuse_bundled: bool = True
    n: int = Field(240, gt=10, le=100_000)
    n_dense: int = Field(100, ge=0, le=100_000)
    n_fine: int = Field(300, ge=0, le=100_000)
    """Runs of the second, finely settled dense plan (enginecal.control.com_data)."""
    n_ff: int = Field(200, ge=0, le=100_000)
    """Runs where the controllers run: the feed-forward's commands on the maps stage's maps,
    with spark retard and cam offsets (enginecal.control.com_data.feedforward_plan)."""
    seed: int = Field(0, ge=0)
    validate_com: bool = Field(True, alias="validate")
    """Run the validation steps (Figs. 6-6 to 6-8) on the engine (a few minutes)."""


class ControlConfig(_Section):
    """Chapter 7: the torque-demand scenarios under feed-forward and NMPC."""

    scenarios: list[str] = ["torque_step_1500", "torque_step_3000", "tip_in_3300"]
    plants: list[Literal["com", "com-mismatch", "hifi"]] = ["com", "com-mismatch", "hifi"]
    controllers: list[Literal["ff", "nmpc"]] = ["ff", "nmpc"]
    control_horizon: int = Field(2, ge=1, le=10)
    prediction_horizon: int = Field(3, ge=1, le=20)


class CriteriaConfig(_Section):
    """The targets the report judges each stage by (met / not met)."""

    within_5pct_min: float = Field(0.95, ge=0, le=1.5)
    """Share of held-out runs within ±5 % for the sensors and inverse networks (§3.5, 5.3)."""
    com_steady_torque_error_max_pct: float = Field(3.0, gt=0)
    com_map_response_time_tol: float = Field(0.2, gt=0)
    """|MAP response time of the COM / the engine's − 1| (issue: within 20 %)."""


class RunConfig(_Section):
    """Everything ``enginecal run`` does, by stage (see ``pipeline/presets/quick.toml``)."""

    preset: Literal["quick", "full"]
    description: str = ""
    workers: int | None = Field(None, ge=1, le=1024)
    """Local worker processes of the campaigns (default: all cores)."""
    scheduler: str | None = None
    """A Dask scheduler address (``tcp://host:8786``) for the campaigns instead of local
    processes (``pip install 'dask[distributed]'`` on every worker)."""
    campaigns: CampaignsConfig
    stability: StabilityConfig
    engine: EngineConfig = EngineConfig()
    sensors: BurnCascadeConfig = BurnCascadeConfig()
    inverse: BurnCascadeConfig = BurnCascadeConfig(start=8)
    maps: MapsConfig = MapsConfig()
    com: ComConfig = ComConfig()
    control: ControlConfig = ControlConfig()
    criteria: CriteriaConfig = CriteriaConfig()

    def section(self, name: str) -> dict[str, Any]:
        """One section's settings as plain JSON data (what a stage's cache key hashes)."""
        return getattr(self, name).model_dump(mode="json")


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _preset_text(name: str) -> str:
    if name not in PRESETS:
        raise bad("--preset", repr(name), " or ".join(PRESETS))
    return (resources.files("enginecal.pipeline") / "presets" / f"{name}.toml").read_text(
        encoding="utf-8")


def load_run_config(path: str | os.PathLike[str] | None = None,
                    preset: str | None = None) -> RunConfig:
    """The run configuration: ``preset`` (or the ``preset`` key of ``path``, default
    ``quick``) with the tables of the ``run.toml`` at ``path`` laid over it."""
    user: dict[str, Any] = {}
    if path is not None:
        from enginecal.io import check_input_file

        p = check_input_file(path, "--config")
        try:
            user = tomllib.loads(p.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise bad("--config", repr(str(p)), f"a UTF-8 TOML file ({exc})") from None
    if preset is not None and user.get("preset", preset) != preset:
        user = {**user, "preset": preset}  # --preset wins over the file's base
    name = preset or user.get("preset", "quick")
    if not isinstance(name, str):
        raise bad("run.preset", repr(name), " or ".join(PRESETS))
    base = tomllib.loads(_preset_text(name))
    try:
        return RunConfig.model_validate(_merge(base, user))
    except ValidationError as exc:
        raise first_error(exc, "run") from None


def config_hash(cfg: RunConfig) -> str:
    """sha256 of the whole configuration (for the report's provenance)."""
    text = json.dumps(cfg.model_dump(mode="json", by_alias=True), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


"""Frozen, keyword-only configuration of the pursuit world (paper §II, Table I).

Every constant of the simulation is a field here with the paper's default, so a
log or a checkpoint that stores ``dataclasses.asdict(cfg)`` says exactly which
world produced it.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any, Literal

CaptureRule = Literal["swept", "point"]
Detail = Literal["full", "agents"]

_SCENARIO_RE = re.compile(r"^P(\d+)-E(\d+)$")


class ConfigError(ValueError):
    """A configuration value that cannot describe a valid world."""


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """How many pursuers chase how many evaders (``P{N}-E{M}``, N > M >= 1)."""

    n_pursuers: int
    """N: the number of pursuing vehicles (learning agents)."""
    n_evaders: int
    """M: the number of evading vehicles."""

    def __post_init__(self) -> None:
        if self.n_evaders < 1:
            raise ConfigError(f"scenario {self.name}: needs at least one evader (M >= 1)")
        if self.n_pursuers <= self.n_evaders:
            raise ConfigError(
                f"scenario {self.name}: the paper requires more pursuers than evaders (N > M)"
            )

    @property
    def name(self) -> str:
        return f"P{self.n_pursuers}-E{self.n_evaders}"

    @classmethod
    def parse(cls, text: str) -> Scenario:
        """Parse ``P6-E3`` style names; raises :class:`ConfigError` on anything else."""
        m = _SCENARIO_RE.match(text.strip().upper())
        if m is None:
            raise ConfigError(f"scenario {text!r}: expected the form P<N>-E<M>, e.g. P6-E3")
        return cls(n_pursuers=int(m.group(1)), n_evaders=int(m.group(2)))


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """The world's rules: Table I, eq. 14, and the choices the paper leaves open."""

    max_steps: int = 800
    """st: an episode is truncated after this many decision steps (Table I)."""
    step_length: float = 1.0
    """Seconds of SUMO time per decision step."""
    warmup_steps: int = 50
    """Steps of background driving before step 0 (the authors' code uses 50)."""
    capture_distance: float = 5.0
    """d_min in metres (Table I)."""
    capture_rule: CaptureRule = "swept"
    """'swept': closest approach of the vehicle bodies between two samples;
    'point': front-bumper distance at the sample (the authors' rule)."""
    v_max: float = 20.0
    """Maximum speed of pursuers and evaders, m/s (Table I)."""
    accel: float = 0.5
    """Maximum acceleration of pursuers and evaders, m/s^2 (Table I)."""
    decel: float = 4.5
    """Maximum deceleration of pursuers and evaders, m/s^2 (Table I)."""
    vehicle_length: float = 5.0
    """Body length of pursuers and evaders in metres (SUMO's passenger default)."""
    min_gap: float = 2.5
    """Standstill gap SUMO keeps behind a leader, metres (SUMO's default)."""
    driver_imperfection: float = 0.0
    """Krauss sigma of pursuers and evaders; 0 makes both sides equally able."""
    capture_reward: float = 400.0
    """V: reward to every member of the group whose target is captured (Table II)."""
    time_penalty: float = 0.02
    """c: the dense reward's time coefficient, applied as -c*t (Table II)."""
    distance_gain: float = 5.0
    """sigma: the dense reward's gain on the closed distance d_{t-1} - d_t (Table II)."""
    n_background: int | None = None
    """B: background vehicles; None takes the map's own count."""
    congested_fraction: float = 0.1
    """Share of edges designated congested, which attract background traffic."""
    congestion_attraction: tuple[tuple[int, float], ...] = (
        (5, 0.05),
        (10, 0.02),
        (15, 0.012),
        (25, 0.009),
    )
    """(occupancy upper bound, probability) pairs: a re-routed background vehicle picks a
    designated congested lane with this probability while its count is <= the bound
    (the authors' values); above the last bound, never."""
    time_to_teleport: float = 300.0
    """SUMO's --time-to-teleport: seconds a vehicle may stand before SUMO resolves the jam."""
    background_jam_time: float = 120.0
    """Seconds a background vehicle may stand still before the world takes it out of a jam
    and re-inserts it elsewhere (pursuers and evaders are never moved); 0 disables."""
    pursuer_start: str | None = None
    """Junction id where the pursuers start; None: the corner at minimal x + y."""
    evader_start: str | None = None
    """Junction id where the evaders start; None: the corner at maximal x + y."""
    detail: Detail = "full"
    """'full' also reports background vehicle positions each step; 'agents' omits them."""

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ConfigError("max_steps must be >= 1")
        if self.capture_rule not in ("swept", "point"):
            raise ConfigError(f"capture rule {self.capture_rule!r}: expected 'swept' or 'point'")
        if self.detail not in ("full", "agents"):
            raise ConfigError(f"detail {self.detail!r}: expected 'full' or 'agents'")
        if self.n_background is not None and self.n_background < 0:
            raise ConfigError("n_background must be >= 0")
        if self.background_jam_time < 0:
            raise ConfigError("background_jam_time must be >= 0")
        if not 0.0 <= self.congested_fraction <= 1.0:
            raise ConfigError("congested_fraction must lie in [0, 1]")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        kwargs = {k: v for k, v in data.items() if k in fields}
        if "congestion_attraction" in kwargs:
            kwargs["congestion_attraction"] = tuple(
                (int(a), float(b)) for a, b in kwargs["congestion_attraction"]
            )
        return cls(**kwargs)

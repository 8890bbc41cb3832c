"""Adaptive thresholds ``T_i`` (paper Eq. 27 to 29) and the calibrated default.

- ``paper``: Eq. 28 / 29, a straight line from ``T_min`` to ``T_max`` over the
  key UAV's heading ``[psi_min, psi_max]`` or speed ``[V_min, V_max]``, the
  variable clamped to its range.  Table 2 has ``T_min = 0``, so the threshold
  is 0 at one end of the range (paper-notes section 6); kept as printed.
- ``scheduled`` (default): scheduled on the manoeuvre of the shared reference,
  as Eq. 28/29 intend, but over the manoeuvre time ``tau`` (seconds since the
  current turn started, until ``settle_s`` after it ended) instead of the
  heading: a piecewise-linear envelope of what failure-free flights show at
  each ``tau``, times a margin, plus a noise floor; outside turns a constant.
  ``scripts/formation calibrate`` writes it.

A table is keyed by UAV: by the owner for ``paper`` indices, by the observed
UAV for ``residual`` ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Optional, Sequence

import numpy as np
import yaml

from formation_core.errors import ConfigError
from formation_core.validation import fail, mapping, number

MODELS = ("paper", "scheduled")
#: the top-level keys of a thresholds file (``scripts/formation calibrate`` writes them)
FILE_KEYS = ("scenario", "generated_by", "floor_m", "margin", "settle_s", "paper", "residual")
VARIABLES = ("heading", "speed")


@dataclass(frozen=True)
class PaperThreshold:
    """Eq. 28 (``variable = heading``, x = psi [rad]) or Eq. 29 (``speed``, x = V [m/s])."""

    variable: str
    t_min: float
    t_max: float
    x_min: float
    x_max: float

    def value(self, heading_rad: float, speed_m_s: float) -> float:
        """The threshold [m] at the key UAV's observed value of the scheduling variable."""
        x = heading_rad if self.variable == "heading" else speed_m_s
        span = self.x_max - self.x_min
        if span <= 0:
            return self.t_max
        x = min(max(x, self.x_min), self.x_max)
        return (self.t_max - self.t_min) / span * (x - self.x_min) + self.t_min


@dataclass(frozen=True)
class ScheduledThreshold:
    """A threshold scheduled on the manoeuvre: ``straight_m`` outside turns, a calibrated envelope inside.

    ``turn`` holds ``(tau_s, threshold_m)`` points over the manoeuvre time
    ``tau`` (seconds since the current turn started, up to its end plus the
    settle time); between points the threshold is interpolated linearly, as
    Eq. 28 interpolates between its table values.
    """

    straight_m: float
    turn: tuple[tuple[float, float], ...] = ()

    def value(self, tau_s: Optional[float]) -> float:
        """The threshold [m] at the key UAV's observed value of the scheduling variable."""
        if tau_s is None or not self.turn:
            return self.straight_m
        taus = [p[0] for p in self.turn]
        if tau_s > taus[-1]:
            return self.straight_m
        return float(np.interp(tau_s, taus, [p[1] for p in self.turn]))


@dataclass(frozen=True)
class ThresholdTable:
    """The thresholds one scenario uses, per UAV (Table 2's analogue)."""

    model: str
    settle_s: float = 10.0
    floor_m: float = 0.3  #: the calibrated floor (``floor_m`` of the file): FLOOR_SIGMAS x the noise it assumes
    paper: Mapping[int, PaperThreshold] = field(default_factory=dict)
    scheduled: Mapping[int, ScheduledThreshold] = field(default_factory=dict)

    def threshold(self, key_uav: int, tau_s: Optional[float], heading_rad: float, speed_m_s: float) -> float:
        """``T_i`` for the entry keyed by ``key_uav`` at manoeuvre time ``tau_s`` (None outside turns)."""
        if self.model == "paper":
            return self.paper[key_uav].value(wrap_angle(heading_rad), speed_m_s)
        return self.scheduled[key_uav].value(tau_s)

    def with_floor(self, threshold_m: float, floor_m: float) -> float:
        """``threshold_m`` under a floor of ``floor_m`` instead of the calibrated one: a value the
        calibrated floor set is replaced, one the failure-free flights set is kept, at least ``floor_m``."""
        return max(floor_m, threshold_m if threshold_m > self.floor_m * (1.0 + 1e-9) else 0.0)


def wrap_angle(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


_PARSED: dict[tuple, object] = {}  #: (file, mtime, size) -> its YAML, parsed once per process


def _parsed(path: Path) -> object:
    """The YAML of a thresholds file, parsed once per process while the file does not change (read only here):
    each of the 50 monitors of a pod loads the table, and the pure-Python parser took 0.3 s a monitor on the
    100-UAV table; libyaml's parser is used where PyYAML has it."""
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _PARSED:
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        _PARSED.clear()
        _PARSED[key] = yaml.load(path.read_text(encoding="utf-8"), Loader=loader)
    return _PARSED[key]


def read_file(path: Path, key: str = "fdi.thresholds_file") -> Mapping:
    """The YAML mapping of a thresholds file; a ConfigError naming ``key`` when it is not one (missing, not UTF-8
    YAML, or no mapping: its text is not repeated, as the file may be anything, ``/etc/passwd`` once)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{key}: {path} does not exist or is not a file; expected a thresholds table written by "
                          "`scripts/formation calibrate`")
    try:
        raw = _parsed(path)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{key}: {path}: not valid YAML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{key}: {path}: not a UTF-8 text file; expected a thresholds table written by "
                          "`scripts/formation calibrate`") from None
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{key}: {path}: not a thresholds table (expected a YAML mapping of {list(FILE_KEYS)}, as "
                          "`scripts/formation calibrate` writes)")
    return raw


def load_table(path: Path, method: str, model: str, ids: Sequence[int], settle_s: float,
               scenario: object = "SCENARIO") -> ThresholdTable:
    """The ``method`` / ``model`` part of a thresholds file written by ``scripts/formation calibrate``.

    Raises
    ------
    ConfigError : a missing file, or a table without a row for some UAV of ``ids``, naming the key
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"fdi.thresholds_file: {path} does not exist; write it with "
                          f"`scripts/formation calibrate {scenario} --out {path}`")
    raw = read_file(path)
    key = path.name
    if method == "conformance":
        # no table: the conformance residual is the noise of two fixes in every manoeuvre; only the floor
        # (the noise the file was calibrated for) is read (formation_core.fdi.conformance)
        top = mapping(raw, key, FILE_KEYS)
        floor = number(top, "floor_m", key, 0.3, check=lambda x: x > 0, allowed="a floor > 0 [m]")
        return ThresholdTable(model=model, settle_s=settle_s, floor_m=floor,
                              paper={u: PaperThreshold("heading", floor, floor, 0.0, 0.0) for u in ids},
                              scheduled={u: ScheduledThreshold(floor) for u in ids})
    top = mapping(raw, key, FILE_KEYS, (method,))
    part = mapping(top[method], f"{key}.{method}", MODELS, MODELS)
    table = part[model]
    if not isinstance(table, Mapping) or set(table) != set(ids):
        raise fail(f"{key}.{method}.{model}", sorted(table) if isinstance(table, Mapping) else table,
                   f"one entry for each UAV {list(ids)}")
    paper, sched = {}, {}
    nonneg = dict(check=lambda x: x >= 0, allowed="a threshold >= 0 [m]")
    for uid, row in table.items():
        rk = f"{key}.{method}.{model}.{uid}"
        if model == "paper":
            d = mapping(row, rk, ("variable", "t_min", "t_max", "x_min", "x_max"),
                        ("variable", "t_min", "t_max", "x_min", "x_max"))
            if d["variable"] not in VARIABLES:
                raise fail(f"{rk}.variable", d["variable"], f"one of {list(VARIABLES)}")
            paper[uid] = PaperThreshold(variable=d["variable"], t_min=number(d, "t_min", rk, **nonneg),
                                        t_max=number(d, "t_max", rk, **nonneg), x_min=number(d, "x_min", rk),
                                        x_max=number(d, "x_max", rk))
        else:
            d = mapping(row, rk, ("straight_m", "turn"), ("straight_m", "turn"))
            pts = d["turn"]
            ok = isinstance(pts, list) and all(
                isinstance(p, list) and len(p) == 2 and all(isinstance(x, (int, float)) and x >= 0 for x in p)
                for p in pts)
            if not ok or [p[0] for p in pts] != sorted(p[0] for p in pts):
                raise fail(f"{rk}.turn", pts, "a list of [tau_s, threshold_m] pairs, tau increasing, all >= 0")
            sched[uid] = ScheduledThreshold(straight_m=number(d, "straight_m", rk, **nonneg),
                                            turn=tuple((float(a), float(b)) for a, b in pts))
    floor = number(top, "floor_m", key, 0.3, check=lambda x: x > 0, allowed="a floor > 0 [m]")
    return ThresholdTable(model=model, settle_s=settle_s, floor_m=floor, paper=paper, scheduled=sched)

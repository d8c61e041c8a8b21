"""The distance model d = a / r_g + b (Eq. 6) and its D-base of per-mask coefficient pairs (5.2.1).

File format (JSON): ``{"format": "fleetform-dbase-1", "model": "d = a / r_g + b",
"entries": [{"theta_deg": 0.0, "side": false, "a": 0.5, "b": 0.1, "rmse_m": 0.004, "n": 20}, ...]}``
with one entry per mask of the M-base (``side`` marks the supplementary side masks): the front
masks' orientations lie evenly round the circle (72, every 5 degrees, in the shipped one), and a
file whose entries do not is refused.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fleetform._fields import Flag, Number, WholeNumber, first_error
from fleetform.errors import InputError

__all__ = ["DistanceModel", "default_dbase", "fit_distance", "load_dbase", "save_dbase"]

FORMAT = "fleetform-dbase-1"


class _Entry(BaseModel):
    # (pydantic's lax types took "yes" for side, "0.5" and true for a, "20" for n)
    model_config = ConfigDict(extra="forbid")
    theta_deg: Number = Field(ge=0.0, lt=360.0)
    side: Flag = False
    a: Number = Field(gt=0.0, lt=10.0)
    b: Number = Field(gt=-10.0, lt=10.0)
    rmse_m: Number = Field(ge=0.0)
    n: WholeNumber = Field(ge=2)

    @field_validator("theta_deg", "a", "b", "rmse_m")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v


class _File(BaseModel):
    model_config = ConfigDict(extra="forbid")
    format: str
    model: str = "d = a / r_g + b"
    entries: list[_Entry] = Field(min_length=1)

    @field_validator("format")
    @classmethod
    def _fmt(cls, v: str) -> str:
        if v != FORMAT:
            raise ValueError(f"unknown D-base format {v!r}, expected {FORMAT!r}")
        return v


@dataclass(frozen=True, slots=True)
class DistanceModel:
    """A fitted D-base: d = a / r_g + b per orientation (Eq. 6).

    Attributes
    ----------
    theta_deg : (K,) float, degrees (orientation of each mask)
    side : (K,) bool (side masks)
    a, b : (K,) float, metres
    rmse_m : (K,) float, metres, residual of each fit
    n : (K,) int, samples of each fit
    """

    theta_deg: NDArray[np.float64]
    side: NDArray[np.bool_]
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    rmse_m: NDArray[np.float64]
    n: NDArray[np.int64]

    def entry(self, theta_deg: float, side: bool = False) -> int:
        """Index of the entry nearest to ``theta_deg`` (of the same kind when there is one)."""
        diff = np.abs((self.theta_deg - theta_deg + 180.0) % 360.0 - 180.0)
        same = self.side == side
        if same.any():
            diff = np.where(same, diff, np.inf)
        return int(np.argmin(diff))

    def distance(self, theta_deg: float, scale: float, side: bool = False) -> float:
        """Distance in metres of a NAO recognised with orientation ``theta_deg`` at scale r_g."""
        if not (math.isfinite(scale) and scale > 0.0):
            raise InputError(f"scale: must be a positive number, got {scale}")
        if not math.isfinite(theta_deg):  # (NaN matched the first entry)
            raise InputError(f"theta_deg: must be a finite number of degrees, got {theta_deg}")
        k = self.entry(theta_deg, side)
        return float(self.a[k] / scale + self.b[k])  # Eq. (6)

    def table(self) -> list[dict[str, float | int | bool]]:
        return [
            {
                "theta_deg": float(t),
                "side": bool(s),
                "a": float(a),
                "b": float(b),
                "rmse_m": float(e),
                "n": int(n),
            }
            for t, s, a, b, e, n in zip(
                self.theta_deg, self.side, self.a, self.b, self.rmse_m, self.n, strict=True
            )
        ]


def _model(x: NDArray[np.float64], a: float, b: float) -> NDArray[np.float64]:
    return a * x + b


def fit_distance(
    theta_deg: Sequence[float],
    samples: Sequence[tuple[ArrayLike, ArrayLike]],
    side: Sequence[bool] | None = None,
) -> DistanceModel:
    """Fit d = a / r_g + b for each orientation (scipy ``curve_fit``, robust soft-L1 loss in d).

    Parameters
    ----------
    theta_deg : K orientations, degrees
    samples : K pairs (distances_m, scales), each two arrays of equal length >= 2
    side : K flags for side masks
    """
    from scipy.optimize import curve_fit

    if len(theta_deg) != len(samples):
        raise InputError("fit_distance: need one sample set per orientation")
    rows = []
    for t, (d, r) in zip(theta_deg, samples, strict=True):
        d_arr = np.asarray(d, dtype=np.float64).ravel()
        r_arr = np.asarray(r, dtype=np.float64).ravel()
        ok = np.isfinite(d_arr) & np.isfinite(r_arr) & (r_arr > 0)
        d_arr, r_arr = d_arr[ok], r_arr[ok]
        if d_arr.size < 2 or np.unique(r_arr).size < 2:
            raise InputError(f"fit_distance: orientation {t} deg has fewer than 2 usable samples")
        x = 1.0 / r_arr
        # A robust loss: a sample whose scale came from a wrong tuple group should not bend the fit.
        (a, b), _ = curve_fit(
            _model, x, d_arr, p0=(0.6, 0.0), method="trf", loss="soft_l1", f_scale=0.02
        )
        rmse = float(np.sqrt(np.mean((_model(x, a, b) - d_arr) ** 2)))
        rows.append((float(t) % 360.0, float(a), float(b), rmse, int(d_arr.size)))
    arr = np.array(rows, dtype=np.float64)
    return DistanceModel(
        theta_deg=arr[:, 0],
        side=np.array(side if side is not None else [False] * len(rows), dtype=bool),
        a=arr[:, 1],
        b=arr[:, 2],
        rmse_m=arr[:, 3],
        n=arr[:, 4].astype(np.int64),
    )


def _from_file(f: _File) -> DistanceModel:
    e = f.entries
    return DistanceModel(
        theta_deg=np.array([x.theta_deg for x in e]),
        side=np.array([x.side for x in e], dtype=bool),
        a=np.array([x.a for x in e]),
        b=np.array([x.b for x in e]),
        rmse_m=np.array([x.rmse_m for x in e]),
        n=np.array([x.n for x in e], dtype=np.int64),
    )


def _degrees(values: Sequence[float]) -> str:
    """'50, 55, 60, ..., 355 deg': a few of ``values`` (sorted), for a message."""
    shown = [f"{v:g}" for v in values]
    if len(shown) > 5:
        shown = [*shown[:3], "...", shown[-1]]
    return ", ".join(shown) + " deg"


#: Orientations closer than this (degrees) are one orientation of the grid.
_GRID_TOL_DEG = 1e-3


def _grid_problem(theta_deg: NDArray[np.float64]) -> str | None:
    """What keeps the front masks' orientations (side masks aside) from lying evenly round the
    circle, as one entry per mask of an M-base does (``build_mbase``: every ``step_deg`` from 0,
    72 at the paper's 5 degrees), or None. A D-base cut short, or an entry moved, would leave
    ``entry`` to pick the nearest one for every orientation it lacks."""
    t = np.sort(np.asarray(theta_deg, dtype=np.float64))
    n = t.size
    if n == 0:
        return "no entries but side ones (one entry per mask of the M-base, all round the circle)"
    if n == 1:
        return (
            f"only one orientation ({t[0]:g} deg), where an M-base's masks go all round the circle"
        )
    gaps = np.diff(np.append(t, t[0] + 360.0))
    if np.all(np.abs(gaps - 360.0 / n) <= _GRID_TOL_DEG):
        return None
    # the spacing most entries keep says which grid the file was cut from
    values, counts = np.unique(np.round(gaps, 3), return_counts=True)
    ok = values > _GRID_TOL_DEG
    step = float(values[ok][np.argmax(counts[ok])]) if ok.any() else 0.0
    k = 360.0 / step if step > 0 else 0.0
    if step <= 0 or abs(k - round(k)) > 1e-6 * k:
        listed = _degrees(t.tolist())
        return f"its {n} orientations are not evenly spaced round the circle ({listed})"
    grid = (t[0] + step * np.arange(int(round(k)))) % 360.0
    off = (t[:, None] - grid[None, :] + 180.0) % 360.0 - 180.0
    on = np.abs(off) <= _GRID_TOL_DEG
    missing = sorted(float(g) for g in grid[~on.any(axis=0)])
    odd = sorted(float(x) for x in t[~on.any(axis=1)])
    twice = sorted({float(g) for g, c in zip(grid, on.sum(axis=0), strict=True) if c > 1})
    said = [
        f"{len(missing)} missing ({_degrees(missing)})" if missing else "",
        f"{len(odd)} off the grid ({_degrees(odd)})" if odd else "",
        f"{len(twice)} given twice ({_degrees(twice)})" if twice else "",
    ]
    return (
        f"{n} orientations, where a grid of every {step:g} deg from {t[0]:g} has {len(grid)}: "
        + "; ".join(x for x in said if x)
    )


def _parse(obj: object, where: str) -> DistanceModel:
    # (pydantic's message for what is not an object names the model: "instance of _File")
    if not isinstance(obj, dict):
        raise InputError(
            f'{where}: a D-base file holds a JSON object {{"format": "{FORMAT}", "entries": '
            f"[...]}}, not {type(obj).__name__}"
        )
    try:
        model = _from_file(_File.model_validate(obj))
    except ValidationError as exc:
        loc, msg, err = first_error(exc)
        if err["type"] == "model_type":  # an entry
            msg = f"must be a JSON object with {', '.join(_Entry.model_fields)}"
        raise InputError(f"{where}: corrupt D-base at '{loc}': {msg}") from None
    problem = _grid_problem(model.theta_deg[~model.side])
    if problem is not None:
        raise InputError(f"{where}: inconsistent D-base (side masks aside): {problem}")
    return model


def load_dbase(path: str | Path) -> DistanceModel:
    """Read a D-base JSON file; InputError naming the problem if it is missing or corrupt."""
    from fleetform._io import read_json

    return _parse(read_json(Path(path)), str(path))


def save_dbase(model: DistanceModel, path: str | Path) -> None:
    """Write a D-base JSON file atomically."""
    from fleetform._io import write_json_atomic

    write_json_atomic(
        Path(path), {"format": FORMAT, "model": "d = a / r_g + b", "entries": model.table()}
    )


def default_dbase() -> DistanceModel:
    """The D-base shipped with fleetform (calibrated in the simulated world)."""
    import json

    ref = resources.files("fleetform.vision").joinpath("data/dbase.json")
    try:
        obj = json.loads(ref.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"shipped D-base missing or unreadable ({exc})") from None
    return _parse(obj, "shipped D-base")

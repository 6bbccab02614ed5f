"""``ebus_mc.network(...)``: a network sweep from Python, with names and paths as on the command line.

The root API (``ebus_mc.api``) re-exports these (``ebus_mc.network(...)`` is ``run(...)``); they live here,
in the layer of the sweeps they run, so that the package needs no import up to the API layer.
"""

from __future__ import annotations

# Lazy imports: start-up time (JAX, scipy, shapely, pyproj, rasterio and gtfs-kit load only when a feed is read, a mission made or a sweep run)

import dataclasses
import json
import os
from pathlib import Path
from typing import Any, Mapping


@dataclasses.dataclass(frozen=True)
class NetworkResult:
    """A network sweep read back: ``summary`` (network_summary.json), ``trips`` (trips.parquet, one row a trip
    and sample), ``blocks`` (blocks.parquet, one row a block and sample) and the folder."""

    summary: dict
    trips: Any
    blocks: Any
    folder: Path


def load_network_sweep(folder: str | os.PathLike) -> NetworkResult:
    import pandas as pd

    f = Path(folder)
    return NetworkResult(summary=json.loads((f / "network_summary.json").read_text()),
                         trips=pd.read_parquet(f / "trips.parquet"), blocks=pd.read_parquet(f / "blocks.parquet"),
                         folder=f)


def run(net, vehicle=None, spec="paper-2018", overrides: Mapping[str, Any] | None = None, *, n: int = 256,
        out: str | os.PathLike = "runs/network", sampler: str = "sobol", seed: int = 0,
        chargers: Mapping[str, float] | None = None, battery_kwh: float | None = None,
        variants: int = 4, blocks: list[str] | None = None, date: str | None = None,
        elevation: str | os.PathLike | None = None, dem: str | os.PathLike | None = None,
        dt: float | None = None, progress: bool = False, overwrite: bool = False,
        workers: int | None = None, scheduler: str | None = None) -> NetworkResult:
    """Every trip and block of a network, ``n`` samples each, as ``ebus-mc network sweep``; returns it read back.

    ``net``: a network folder (``ebus-mc network import``), a ``Network``, or a GTFS feed (imported for
    ``date`` with ``elevation``/``dem``, not written). ``chargers``: {stop_id: kW}. docs/network.md.
    """
    from .._xla import DEFAULT_DT
    from ..model import SimConfig
    from ..noise.spec import Spec, load_spec
    from ..params import BusParams, load_params
    from .gtfs import import_feed
    from .sweep import NetworkSettings, run_network, with_battery_kwh
    from .tables import Network, load_network

    if not isinstance(net, Network):
        p = Path(net)
        net = load_network(p) if (p / "network.json").is_file() else import_feed(p, date=date, elevation_csv=elevation,
                                                                                  dem=dem)
    s = spec if isinstance(spec, Spec) else load_spec(spec)
    if isinstance(vehicle, BusParams):
        if overrides:
            raise ValueError("give overrides with a vehicle name or file, not with a BusParams object")
        params = vehicle
    else:
        params = load_params(None, dict(overrides or {}), vehicle=vehicle)
    if battery_kwh is not None:
        params = with_battery_kwh(params, battery_kwh)
    settings = NetworkSettings(chargers=tuple((str(k), float(v)) for k, v in (chargers or {}).items()),
                               variants=variants)
    folder = run_network(net, s, n=n, sampler=sampler, seed=seed, out_dir=out, params=params,
                         config=SimConfig(dt=DEFAULT_DT if dt is None else dt), settings=settings, block_ids=blocks,
                         overwrite=overwrite, progress=progress, workers=workers, scheduler=scheduler)
    return load_network_sweep(folder)

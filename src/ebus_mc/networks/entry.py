"""A network sweep folder read back (``NetworkResult``): what ``ebus_mc.network(...)`` returns.

The root API (``ebus_mc.api``) re-exports these; ``ebus_mc.network`` itself is a face function there (it
reads the feed, the spec and the vehicle by name). They live here, in the layer of the sweeps that write the
folder, so that the package needs no import up to the API layer.
"""

from __future__ import annotations

# Lazy imports: start-up time (pandas loads only when a folder is read)

import dataclasses
import json
import os
from pathlib import Path
from typing import Any


@dataclasses.dataclass(frozen=True)
class NetworkResult:
    """A network sweep read back: ``summary`` (network_summary.json), ``trips`` (trips.parquet, one row a trip
    and sample), ``blocks`` (blocks.parquet, one row a block and sample), the folder, and ``deadheads``
    (deadheads.parquet, one row a driven deadhead and sample; None for a folder written without it)."""

    summary: dict
    trips: Any
    blocks: Any
    folder: Path
    deadheads: Any = None


def load_network_sweep(folder: str | os.PathLike) -> NetworkResult:
    import pandas as pd

    f = Path(folder)
    return NetworkResult(summary=json.loads((f / "network_summary.json").read_text()),
                         trips=pd.read_parquet(f / "trips.parquet"), blocks=pd.read_parquet(f / "blocks.parquet"),
                         folder=f, deadheads=pd.read_parquet(f / "deadheads.parquet")
                         if (f / "deadheads.parquet").is_file() else None)


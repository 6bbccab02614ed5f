"""Networks from a GTFS feed: import, schedule-driven missions, blocks, network sweeps and their summaries.

    GTFS feed (+ elevation CSV or DEM) --gtfs.import_feed--> Network --tables.write_network--> NET/ (Parquet)
    Network trip + MissionFactors + seed --missions.schedule_mission--> Cycle (stop to stop, on the timetable)
    Network blocks + spec + vehicle --sweep.run_network--> DIR/ trips.parquet, blocks.parquet, network_summary.json

See docs/network.md.
"""

import sys
import types

from .blocks import BlockRule, form_blocks, make_blocks, read_blocks_csv
from .gtfs import import_feed, parse_route_types
from .tables import Network, NetworkError, load_network, write_network

__all__ = ["BlockRule", "Network", "NetworkError", "form_blocks", "import_feed", "load_network", "make_blocks",
           "parse_route_types", "read_blocks_csv", "write_network"]


class _CallableModule(types.ModuleType):
    """``ebus_mc.network(...)`` is the public API's network sweep (``entry.run``, re-exported as
    ``ebus_mc.api.network``), while this package stays the library it calls: the package and the root function
    share one name, so the package is made callable."""

    def __call__(self, *args, **kwargs):
        from .entry import run  # lazy: the package loads without the sweep machinery until it is called

        return run(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule

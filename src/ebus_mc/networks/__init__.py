"""Networks from a GTFS feed: import, schedule-driven missions, blocks, network sweeps and their summaries.

    GTFS feed (+ elevation CSV or DEM) --gtfs.import_feed--> Network --tables.write_network--> NET/ (Parquet)
    Network trip + MissionFactors + seed --missions.schedule_mission--> Cycle (stop to stop, on the timetable)
    Network blocks + spec + vehicle --sweep.run_network--> DIR/ trips.parquet, blocks.parquet, network_summary.json

The root API calls ``sweep.run_network`` as ``ebus_mc.network(...)`` (``ebus_mc.api``); the package is named ``networks`` so that
no module shares a name with a public function. See docs/network.md.
"""

from .blocks import BlockRule, form_blocks, make_blocks, read_blocks_csv
from .gtfs import import_feed, parse_route_types
from .tables import Network, NetworkError, load_network, write_network

__all__ = ["BlockRule", "Network", "NetworkError", "form_blocks", "import_feed", "load_network", "make_blocks",
           "parse_route_types", "read_blocks_csv", "write_network"]

"""Sizing a battery and a terminus charger for a day's block of trips, at a chosen reliability.

    block file --blocks.load_block--> Block
    Block + spec --run_blocks--> block sweep folder (one row per block; resumable)
    block sweep folder (or a plain sweep folder: one trip) --size_folder--> required usable energy
        (new pack, end of life), probability of finishing, trips completed, least charger power

See docs/sizing.md.
"""

from .analysis import RELIABILITIES, block_outcomes, replay, size
from .charging import Pack, layover
from .folder import SizingError, is_block_folder, load_block_sweep, size_folder
from .run import run_blocks, trip_seed

__all__ = ["RELIABILITIES", "Pack", "SizingError", "block_outcomes", "is_block_folder", "layover",
           "load_block_sweep", "replay", "run_blocks", "size", "size_folder", "trip_seed"]

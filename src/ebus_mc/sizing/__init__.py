"""Sizing a battery and a terminus charger for a day's block of trips, at a chosen reliability.

    block file --blocks.load_block--> Block
    Block + spec --run_blocks--> block sweep folder (one row per block; resumable)
    block sweep folder (or a plain sweep folder: one trip) --size_folder--> required usable energy
        (new pack, end of life), probability of finishing, trips completed, least charger power

See docs/sizing.md.
"""

#: Names loaded on first use, by module: reading and checking a block file (``sizing.blocks``) needs no JAX,
#: while the charging replay and the runs import it (seconds), so a bad block name fails fast.
_LAZY = {"RELIABILITIES": "analysis", "block_outcomes": "analysis", "replay": "analysis", "size": "analysis",
         "Pack": "charging", "layover": "charging", "SizingError": "folder", "is_block_folder": "folder",
         "load_block_sweep": "folder", "size_folder": "folder", "run_blocks": "run", "trip_seed": "run"}


def __getattr__(name):
    if name in _LAZY:
        import importlib  # lazy: the whole point of this function (see _LAZY)

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["RELIABILITIES", "Pack", "SizingError", "block_outcomes", "is_block_folder", "layover",
           "load_block_sweep", "replay", "run_blocks", "size", "size_folder", "trip_seed"]

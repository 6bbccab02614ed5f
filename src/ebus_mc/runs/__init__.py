"""Running batches into folders: the engine (chunks, shards, threads), sweeps, the run-folder store, the
summaries and the Dask runner (docs/INTERFACES.md)."""

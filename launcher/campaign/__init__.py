"""``d3arc campaign``: many missions, each the full stack as ``d3arc run`` starts it, run on Dask
distributed (a local cluster on loopback, or any scheduler given by address), resumable from its
output folder. ``plan`` turns a request into missions, ``store`` keeps the campaign's records,
``task`` runs one mission on a worker, ``runner`` drives the engine, the progress bar and the table."""

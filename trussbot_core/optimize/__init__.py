"""``trussbot optimize``: CMA-ES over gait and model parameters, evaluated on Dask (docs/optimize.md).

- :mod:`.parameters` — parameter vectors, bounds, their place in a configuration; buildable tendon
  attachment moves;
- :mod:`.objectives` — the objective registry (``ring-twist``, ``gripper-opening``,
  ``two-chain-hardware``);
- :mod:`.evaluate` — one evaluation on a worker, the Dask client / LocalCluster;
- :mod:`.search` — the CMA-ES loop with checkpoint and resume;
- :mod:`.history` — history.csv / history.json / convergence.png;
- :mod:`.cli` — the ``optimize`` subcommand.
"""

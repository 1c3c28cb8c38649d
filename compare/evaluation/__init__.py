"""Policies flown in the simulator and measured against the PDE: the MFG controller's
evaluation (``evaluate-mfg``, :mod:`.evaluate_cli`), its UAV density against m(x, t)
(``density``, :mod:`.density_cli`, with the binning :mod:`.density` and the distances
:mod:`.metrics`), the consistency of the two halves as the swarm grows (:mod:`.consistency`)
and a heuristic's sharded evaluation (``evaluate-sharded``, :mod:`.shard_eval`)."""

"""ε-Nash certificates of the mean-field equilibrium for finite swarms (``mfaoi-compare
certify``): the certificate of one swarm size (:mod:`.certificates`), the deviations UAV 0
tries (:mod:`.deviations`, and the learned best response, :mod:`.learned`), the page's summary
(:mod:`.summary`) and the command with its resumable loop over the grid (:mod:`.cli`)."""

"""Multi-seed plans (``mfaoi-compare seeds``): every method of a plan over training seeds,
evaluated on the same common-random-number episodes. One concept per module: the plan file,
its named budgets and its methods' own settings (:mod:`.plan`), one run and its
``result.json`` record (:mod:`.cells`), its runs on the engine's scheduler (:mod:`.pool`), the
records read back (:mod:`.table`), the aggregate page (:mod:`.report`), the marl-eval export
(:mod:`.marl_eval`) and the command (:mod:`.cli`)."""
